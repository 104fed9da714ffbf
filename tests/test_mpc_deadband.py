"""The NN-MPC of the horizontal world: the deadband surrogate, linearised along the horizon."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agents
import cdra_gym  # noqa: F401  (registers the envs)
from agents.classical import BacklashAgent
from agents.nn_mpc import DeadbandMPCAgent, NNMPCAgent, WorldMPCAgent
from agents.nn_mpc.qp import CondensedMPC, QPSettings, StepData, forced_response, make_qp
from cdra_gym.evaluation import run_episode


def _reset(env_id: str) -> gym.Env:
    env = gym.make(env_id)
    env.reset(seed=0)  # an agent is reset after its env (the Agent protocol)
    return env


def test_nn_mpc_picks_the_surrogate_of_the_envs_world():
    agent = agents.make("nn-mpc")
    assert isinstance(agent, WorldMPCAgent)
    agent.reset(_reset("CDRA-Circle-Horizontal-v0"))
    assert isinstance(agent.active, DeadbandMPCAgent)
    agent.reset(_reset("CDRA-Circle-v0"))
    assert isinstance(agent.active, NNMPCAgent)
    agent.reset(_reset("CDRA-Circle-SoftCable-v0"))  # gravity 9.81: the static surrogate's world
    assert isinstance(agent.active, NNMPCAgent)
    assert isinstance(agents.make("nn-mpc", surrogate=None), NNMPCAgent)


def test_deadband_mpc_tracks_where_the_links_float():
    env = gym.make("CDRA-Circle-Horizontal-v0", max_episode_steps=600)
    agent = agents.make("nn-mpc")
    m = run_episode(env, agent, seed=0).metrics()
    assert m["mse"] < 1e-4, m
    assert agent.stats()["solver_failures"] == 0


def test_the_same_mpc_runs_on_the_rigid_chain_surrogate():
    chain = agents.surrogates.load_surrogate(kind="chain")
    x, u = np.array([0.1, -0.2, 0.3, 0.5, 0.0, -0.5]), np.array([0.6, 0.3, 0.8])
    x_n, a_mat, b_mat = chain.step_and_jacobians(x, u)
    np.testing.assert_allclose(x_n, chain.step(x, u))
    h = 1e-5
    fa = np.array([(chain.step(x + h * e, u) - chain.step(x - h * e, u)) / (2 * h) for e in np.eye(6)]).T
    fb = np.array([(chain.step(x, u + h * e) - chain.step(x, u - h * e)) / (2 * h) for e in np.eye(3)]).T
    np.testing.assert_allclose(a_mat, fa, atol=1e-5)
    np.testing.assert_allclose(b_mat, fb, atol=1e-5)
    env = gym.make("CDRA-Circle-Horizontal-v0", max_episode_steps=300)
    agent = DeadbandMPCAgent(surrogate=chain)
    m = run_episode(env, agent, seed=0).metrics()
    assert m["mse"] < 1e-4 and agent.stats()["solver_failures"] == 0, m


def test_deadband_mpc_held_to_its_nominal_is_the_inverse_deadband():
    # with the deviation priced out the QP returns the nominal plan, whose first step is the ik-bc law
    def actions(agent):
        env = gym.make("CDRA-Rhombus-Horizontal-v0", max_episode_steps=200)
        return run_episode(env, agent, seed=0).actions

    held = actions(DeadbandMPCAgent(input_weight=1e9))
    law = actions(BacklashAgent())
    assert np.abs(held - law).max() < 1e-6


def test_deadband_mpc_rejects_bad_settings():
    with pytest.raises(ValueError, match="control_horizon"):
        DeadbandMPCAgent(prediction_horizon=5, control_horizon=6)
    with pytest.raises(ValueError, match="deviation"):
        DeadbandMPCAgent(deviation=0.0)
    with pytest.raises(ValueError, match="state-space surrogate"):
        DeadbandMPCAgent(surrogate=agents.surrogates.load_surrogate(kind="static"))
    with pytest.raises(RuntimeError, match="reset"):
        DeadbandMPCAgent().act(np.zeros(1), {})


def _step_data(s: QPSettings, rng: np.random.Generator, **kw) -> StepData:
    n = s.prediction_horizon
    return StepData(
        y_free=rng.normal(scale=0.1, size=(n, 2)) + [1.4, 0.0],
        A=np.zeros((0, 2, 2)),
        B=rng.normal(scale=0.3, size=(1, 2, 3)),
        reference=np.tile([1.4, 0.05], (n, 1)),
        u_prev=np.zeros(3),
        u_nominal=np.zeros(3),
        **kw,
    )


def test_a_horizon_varying_response_equal_to_the_arx_one_gives_the_same_moves():
    s = QPSettings(prediction_horizon=12, control_horizon=4)
    d = _step_data(s, np.random.default_rng(0))
    qp = CondensedMPC(s)
    plain = qp.solve(d)
    d.G = forced_response(s, d.A, d.B)
    given = qp.solve(d)
    assert plain.ok and given.ok
    np.testing.assert_allclose(given.moves, plain.moves, atol=1e-9)
    d.G = 2 * d.G  # and it is the G that is used
    assert np.abs(qp.solve(d).moves - plain.moves).max() > 1e-4


def test_step_data_checks_g_and_cvxpy_refuses_it():
    s = QPSettings(prediction_horizon=6, control_horizon=2)
    d = _step_data(s, np.random.default_rng(1), G=np.zeros((5, 6)))
    with pytest.raises(ValueError, match="StepData.G"):
        d.check(s)
    d.G = np.zeros((12, 6))
    with pytest.raises(ValueError, match="daqp"):
        make_qp(s, backend="cvxpy").set_parameters(d)


def test_deadband_mpc_falls_back_to_its_nominal_where_its_model_errs():
    # a tolerance no model meets: after the first step (no error measured yet) the QP never runs
    env = gym.make("CDRA-Circle-Horizontal-v0", max_episode_steps=50)
    agent = DeadbandMPCAgent(model_tolerance=1e-12)
    ep = run_episode(env, agent, seed=0)
    stats = agent.stats()
    assert stats["nominal_steps"] == len(ep.actions) - 1
    assert stats["model_error_rad"] > 0


def test_the_nn_mpc_command_refuses_a_deadband_surrogate_with_a_clear_error(tmp_path, capsys):
    from agents.nn_mpc.cli import main
    from agents.surrogates import DEFAULT_FILES

    with pytest.raises(SystemExit) as exit_:
        main(
            [
                "--task",
                "circle",
                "--steps",
                "2",
                "--surrogate",
                str(DEFAULT_FILES["deadband"]),
                "--out",
                str(tmp_path / "o"),
            ]
        )
    assert exit_.value.code == 2
    assert "DeadbandMPCAgent" in capsys.readouterr().err
