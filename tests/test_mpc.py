"""NN-MPC: the QP (DPP, the condensed DAQP path against cvxpy), the closed loop on known plants, the
Jacobians, the solver-failure fallback and the CLI."""

from __future__ import annotations

import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import cdra_gym  # noqa: F401  (registers the envs)
from agents.nn_mpc import MPCConfig, NNMPCAgent, make_default, make_paper
from agents.nn_mpc.controller import _cvxpy_options
from agents.nn_mpc.plant import surrogate_env
from agents.nn_mpc.predictors import DynamicPredictor
from agents.nn_mpc.qp import CondensedMPC, CvxpyMPC, QPResult, QPSettings, StepData, forced_response
from benchmarks.mpc_report import FIG_DIR
from benchmarks.reports.mpc import TARGET_MSE, render_page
from cdra_gym import paper
from cdra_gym.envs.cdra_env import observation_layout
from cdra_gym.evaluation import run_episode
from cdra_gym.physics import ArmParams, forward_kinematics, gravity_torques, holding_pulley_angles
from cdra_gym.physics.kinematics import COUPLING
from cdra_gym.physics.kinematics import jacobian as kin_jacobian

# ----------------------------------------------------------------------------- test doubles


class KinematicStatic:
    """Test double of a static surrogate: the nominal kinematics with the links backlash/2 below
    their pulleys (gravity holds them on the lower side of the deadband)."""

    kind = "static"
    name = "kinematic-test-double"

    def __init__(self, params: ArmParams | None = None) -> None:
        self.p = params or ArmParams()

    def _q(self, u):
        phi = np.asarray(u, float) - self.p.backlash / 2
        return np.concatenate([phi[..., :1], np.diff(phi, axis=-1)], axis=-1)

    def predict(self, u):
        return forward_kinematics(self._q(u), self.p)

    def jacobian(self, u):
        return kin_jacobian(self._q(u), self.p) @ np.linalg.inv(COUPLING)


class LinearStatic:
    """A known linear plant y = y0 + M (u - u0)."""

    kind = "static"
    name = "linear"

    def __init__(self, m: np.ndarray, y0: np.ndarray, u0: np.ndarray) -> None:
        self.m, self.y0, self.u0 = np.asarray(m, float), np.asarray(y0, float), np.asarray(u0, float)

    def predict(self, u):
        return self.y0 + (np.asarray(u, float) - self.u0) @ self.m.T

    def jacobian(self, u):
        return self.m.copy()


class LinearNARX:
    """A known linear NARX y_{k+1} = a y_k + (1 - a) M u_{k+1} + c (na = 1, nb = 2; u_k has weight 0)."""

    kind = "dynamic"
    na, nb = 1, 2

    def __init__(self, a: float, m: np.ndarray, c: np.ndarray) -> None:
        self.a, self.m, self.c = a, np.asarray(m, float), np.asarray(c, float)

    def step(self, y_hist, u_hist):
        return self.a * y_hist[-1] + (1 - self.a) * self.m @ u_hist[-1] + self.c

    def jacobians(self, y_hist, u_hist):
        return self.a * np.eye(2), np.hstack([np.zeros((2, 3)), (1 - self.a) * self.m])


def _random_step(rng: np.random.Generator, s: QPSettings, na: int = 0, nb: int = 1, far: float = 0.3) -> StepData:
    y0 = np.array([1.4, 0.0]) + rng.normal(size=2) * 0.05
    ref = y0 + np.linspace(0, 1, s.prediction_horizon)[:, None] * rng.normal(size=2) * far
    return StepData(
        y_free=np.tile(y0, (s.prediction_horizon, 1)),
        A=rng.normal(size=(na, 2, 2)) * 0.3,
        B=rng.normal(size=(nb, 2, 3)) * 0.5,
        reference=ref,
        u_prev=rng.uniform(-0.9, 0.9, 3),
        u_nominal=np.zeros(3),
    )


# ----------------------------------------------------------------------------- the QP


@pytest.mark.parametrize(("na", "nb", "extra"), [(0, 1, False), (2, 3, True)])
def test_cvxpy_problem_built_once_solves_every_step_as_a_fresh_one(na, nb, extra):
    """Each step only sets the Parameters of the one problem: a sequence of steps solved with it
    gives the moves that a problem built for each step gives (no Parameter keeps an earlier step's
    value; extra: the joint and acceleration bounds' Parameters too)."""
    s = QPSettings(u_min=-math.pi, u_max=math.pi, joint_bound=0.4, ddu_max=0.05) if extra else QPSettings()
    rng = np.random.default_rng(4)
    opts = _cvxpy_options("CLARABEL")  # interior point: no warm start to tell the two apart
    reused = CvxpyMPC(s, na=na, nb=nb, solver="CLARABEL", solver_options=opts)
    for _ in range(4):
        d = _random_step(rng, s, na, nb, far=0.6)
        if extra:
            d.u_rest = d.u_prev + rng.uniform(-0.3, 0.3, 3)
            d.du_prev = rng.uniform(-0.1, 0.1, 3)
        a = reused.solve(d)
        b = CvxpyMPC(s, na=na, nb=nb, solver="CLARABEL", solver_options=opts).solve(d)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.moves, b.moves, atol=1e-4)  # ~solver accuracy; a stale value: ~0.1


@pytest.mark.parametrize(("na", "nb", "extra"), [(0, 1, False), (1, 2, False), (0, 1, True)])
def test_condensed_daqp_matches_cvxpy(na, nb, extra):
    """Same QP, two solvers: first move within 1e-5 rad, including steps where bounds are active
    (extra: with the default preset's joint and acceleration bounds as well)."""
    s = QPSettings()  # Table 3: |u| <= pi/3, |du| <= pi/16
    if extra:
        s = QPSettings(u_min=-math.pi, u_max=math.pi, joint_bound=0.4, ddu_max=0.05)
    rng = np.random.default_rng(1)
    cv = CvxpyMPC(s, na=na, nb=nb, solver="OSQP", solver_options=_cvxpy_options("OSQP"))
    fast = CondensedMPC(s)
    rate_active = 0
    for _ in range(8):
        d = _random_step(rng, s, na, nb)
        if extra:
            d.u_rest = d.u_prev + rng.uniform(-0.3, 0.3, 3)
            d.du_prev = rng.uniform(-0.1, 0.1, 3)
        a, b = cv.solve(d), fast.solve(d)
        assert a.ok and b.ok
        assert np.abs(a.moves[0] - b.moves[0]).max() < 1e-5
        rate_active += int(np.isclose(np.abs(b.moves).max(), s.du_max))
    assert rate_active > 0  # the comparison covered active rate bounds


def test_forced_response_matches_simulation():
    """G from condensing equals the linear recursion simulated move by move."""
    s = QPSettings(prediction_horizon=12, control_horizon=4)
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(2, 2, 2)) * 0.4, rng.normal(size=(3, 2, 3))
    g = forced_response(s, a, b)
    moves = rng.normal(size=(4, 3))
    du = np.cumsum(np.vstack([moves, np.zeros((8, 3))]), axis=0)  # u_{t+j} - u_t, held after Nc
    dy = np.zeros((12, 2))
    for j in range(12):
        acc = sum(b[i] @ du[j - i] for i in range(3) if j - i >= 0)
        acc = acc + sum(a[i - 1] @ dy[j - i] for i in range(1, 3) if j - i >= 0)
        dy[j] = acc
    np.testing.assert_allclose(g @ moves.ravel(), dy.ravel(), atol=1e-12)


def test_step_data_is_checked():
    s = QPSettings()
    d = _random_step(np.random.default_rng(0), s)
    d.reference = d.reference[:10]
    with pytest.raises(ValueError, match="reference"):
        CondensedMPC(s).solve(d)
    with pytest.raises(ValueError, match="control_horizon"):
        QPSettings(prediction_horizon=5, control_horizon=10)
    with pytest.raises(ValueError, match="preset"):
        MPCConfig(preset="fast")


# ----------------------------------------------------------------------------- Jacobians


def _random_static_surrogate(rng: np.random.Generator, hidden: int = 20):
    from agents.surrogates import MapMinMax, StaticSurrogate, TanhNet

    net = TanhNet(
        rng.normal(size=(hidden, 3)),
        rng.normal(size=hidden),
        rng.normal(size=(2, hidden)) * 0.3,
        rng.normal(size=2) * 0.1,
        MapMinMax(np.array([-1.0, -1.2, -0.8]), np.array([2.0, 1.9, 2.2])),
        MapMinMax(np.array([0.5, -1.0]), np.array([1.6, 1.0])),
    )
    return StaticSurrogate(net)


def test_surrogate_jacobian_matches_finite_differences_and_torch():
    """The analytic Jacobian the MPC linearises with, against central differences and autograd."""
    import torch

    rng = np.random.default_rng(3)
    s = _random_static_surrogate(rng)
    f = s.net.torch_function()
    for u in rng.uniform(-1, 2, (5, 3)):
        jac = s.jacobian(u)
        h = 1e-6
        fd = np.stack([(s.predict(u + h * e) - s.predict(u - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
        np.testing.assert_allclose(jac, fd, atol=1e-7)
        jt = torch.autograd.functional.jacobian(f, torch.tensor(u)).numpy()
        np.testing.assert_allclose(jac, jt, atol=1e-12)


def test_kinematic_double_jacobian_matches_finite_differences():
    k = KinematicStatic()
    u = np.array([0.7, 0.3, 0.9])
    h = 1e-6
    fd = np.stack([(k.predict(u + h * e) - k.predict(u - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(k.jacobian(u), fd, atol=1e-8)


def test_dynamic_predictor_free_response_is_the_model():
    """With a linear NARX the linearised free response is exact: it equals the model simulated."""
    m = np.array([[0.2, -0.4, 0.1], [0.9, 0.5, 0.3]])
    model = LinearNARX(0.6, m, np.array([0.5, 0.0]))
    pred = DynamicPredictor(model)
    u0 = np.array([0.3, 0.2, 0.1])
    pred.reset(np.array([1.5, 0.1]), u0)
    u = u0.copy()
    for k in range(5):
        u = u + 0.01 * (k + 1)
        y_model = pred.observe(np.array([1.5, 0.1]) + 0.001 * k, u)
    free, a, b = pred.linearise(8, y_model, u)
    y, sim = pred._y_hist.copy(), []
    for _ in range(8):
        y = np.vstack([y[1:], model.step(y, np.vstack([u, u]))])
        sim.append(y[-1])
    np.testing.assert_allclose(free, np.array(sim), atol=1e-12)
    np.testing.assert_allclose(a[0], 0.6 * np.eye(2))
    np.testing.assert_allclose(b[0], 0.4 * m)


# ----------------------------------------------------------------------------- closed loops


def _constant_reference(start: np.ndarray, target: np.ndarray, n: int) -> np.ndarray:
    ref = np.tile(target, (n, 1))
    ref[0] = start
    return ref


@pytest.mark.parametrize("backend", ["daqp", "cvxpy"])
def test_linear_plant_offset_free_and_bounds_exact(backend):
    """A mismatched model of a known linear plant reaches a constant reference without offset,
    and the inputs and their rates never leave their bounds. (The input weight is set to 0: it
    trades a small steady error for input effort by design, 7e-5 m here with Table 3's 1e-4.)"""
    p = ArmParams()
    u0 = np.full(3, p.backlash / 2)
    m_true = np.array([[-0.3, 0.1, 0.4], [1.2, 0.8, 0.4]])
    plant = LinearStatic(m_true, np.array([1.6, 0.0]), u0)
    model = LinearStatic(0.7 * m_true + 0.05, np.array([1.58, 0.02]), u0)  # wrong gain and offset
    ref = _constant_reference(np.array([1.6, 0.0]), np.array([1.45, 0.30]), 400)
    env = surrogate_env(plant, ref, params=p)
    agent = NNMPCAgent(
        model,
        backend=backend,
        u_bound=0.9,
        input_target="nominal",
        input_weight=0.0,
        accel_bound=None,  # Table 3's bounds only: this plant is not an arm
        joint_constraints=False,
        fallback_error=None,  # the safeguard's ik-pi law drives an arm, not this plant
    )
    ep = run_episode(env, agent, seed=0)
    err = np.abs(ep.ref_pos[-1] - ep.ee_pos[-1])
    assert err.max() < 1e-6  # offset-free despite the 30 % gain error and the bias
    du = np.diff(ep.pulley_angles, axis=0)
    assert np.abs(ep.pulley_angles).max() <= 0.9 + 1e-9
    assert np.abs(du).max() <= p.pulley_rate_limit + 1e-9
    assert np.isclose(np.abs(du).max(), p.pulley_rate_limit, atol=1e-6)  # the rate bound was active
    assert agent.stats()["solver_failures"] == 0


def test_input_bound_holds_when_the_target_is_out_of_reach():
    p = ArmParams()
    u0 = np.full(3, p.backlash / 2)
    m = np.array([[-0.3, -0.2, -0.1], [1.2, 0.8, 0.4]])
    plant = LinearStatic(m, np.array([1.6, 0.0]), u0)
    ref = _constant_reference(np.array([1.6, 0.0]), np.array([1.6, 3.0]), 200)  # needs u >> bound
    env = surrogate_env(plant, ref, params=p)
    ep = run_episode(
        env, make_paper(surrogate=plant, accel_bound=None, joint_constraints=False, fallback_error=None), seed=0
    )
    assert np.abs(ep.pulley_angles).max() <= p.joint_limit + 1e-9  # Table 3: |u| <= pi/3
    assert np.isclose(ep.pulley_angles.max(), p.joint_limit, atol=1e-6)


def test_forced_solver_failure_is_survived_and_counted(monkeypatch):
    k = KinematicStatic()
    env = gym.make("CDRA-Circle-v0")
    agent = make_default(surrogate=k)
    obs, info = env.reset(seed=0)
    agent.reset(env)
    real = agent.qp.solve
    calls = {"n": 0}

    def flaky(data):
        calls["n"] += 1
        if calls["n"] % 7 == 0:
            return QPResult(np.zeros((10, 3)), 0.0, False, "forced failure")
        return real(data)

    monkeypatch.setattr(agent.qp, "solve", flaky)
    errors = []
    for _ in range(140):
        a = agent.act(obs, info)
        assert env.action_space.contains(a)
        obs, _, _, _, info = env.step(a)
        errors.append(info["tracking_error"])
    assert agent.stats()["solver_failures"] == 20
    assert agent.failure_steps[:2] == [6, 13]
    assert max(errors) < 5e-3  # the repeated move and the shifted plan carried the loop through


@pytest.mark.parametrize("task", list(paper.TASKS))
def test_shipped_nn_mpc_meets_its_tracking_target_on_the_paper_tasks(task):
    """The default agent with the shipped static surrogate, on the physics plant, over the first 4 s
    of each paper task (800 of 4000 steps, the start from the stretched home pose included): MSE
    within the target set for the whole 20 s episode (TARGET_MSE; measured 5.6e-7 on the rhombus,
    1.1e-10 on the circle), without a solver failure or a hand-over to ik-pi."""
    agent = make_default()
    ep = run_episode(gym.make(paper.TASKS[task]), agent, seed=0, max_steps=800)
    assert len(ep.ee_pos) == 801
    assert ep.metrics()["mse"] <= TARGET_MSE[task]
    stats = agent.stats()
    assert stats["solver_failures"] == 0 and stats["fallback_step"] is None


@pytest.mark.slow
@pytest.mark.parametrize("surrogate", ["static", "dynamic"])
@pytest.mark.parametrize("task", list(paper.TASKS))
def test_shipped_nn_mpc_full_episodes_give_the_figures_docs_mpc_reports(task, surrogate):
    """The whole 20 s episode on the physics plant (default preset) with each shipped surrogate:
    the MSE, the largest error and the step count stored in docs/mpc/results.json (the figures of
    docs/mpc.md) come out again bit for bit, and they meet the target."""
    from agents.nn_mpc.run import RunSpec, run
    from agents.surrogates import load_surrogate

    stored = json.loads((FIG_DIR / "results.json").read_text())["paper"][f"{task}|physics|default|{surrogate}"]
    m, _ = run(
        RunSpec(task=task), surrogate=load_surrogate(None, kind=surrogate), static_surrogate=load_surrogate(None)
    )
    assert m["steps"] == stored["steps"] == 4000
    for key in ("mse", "max_error_mm", "max_abs_pulley_rad", "max_slack_m"):
        assert m[key] == stored[key], key
    assert m["mse"] <= TARGET_MSE[task]
    assert m["solver_failures"] == stored["solver_failures"] == 0


PUBLISHED_BOARD = FIG_DIR.parent / "leaderboard" / "leaderboard.json"
SCORED = ("mse", "rmse_mm", "max_error_mm", "steps", "time_on_stop_s", "time_slack_s", "time_at_slip_s")
"""The published row's figures a rerun must give exactly (not the times per step, which are measured)."""


@pytest.mark.parametrize(
    ("name", "task"),
    [
        ("nn-mpc-adaptive", "rhombus-randomized"),
        pytest.param("nn-mpc", "rhombus", marks=pytest.mark.slow),
        pytest.param("nn-mpc-paper", "circle", marks=pytest.mark.slow),
        pytest.param("nn-mpc", "rhombus-horizontal", marks=pytest.mark.slow),
        pytest.param("nn-mpc-adaptive", "circle-softcable", marks=pytest.mark.slow),
    ],
)
def test_the_nn_mpc_agents_score_their_published_leaderboard_rows_exactly(name, task):
    """A whole leaderboard episode of each NN-MPC gives the published board's row bit for bit: the
    composed agent (predictor, estimator, input target, QP, safeguard; the world's agent picked on
    reset) acts as the agent that was scored. The Randomized world's adaptive run is the default check
    (it holds every part: the drawn plant, the box's corners, the cable estimate)."""
    from agents import make
    from cdra_gym.evaluation import evaluate_task

    row = next(
        r
        for r in json.loads(PUBLISHED_BOARD.read_text())["rows"]
        if r["agent"] == name and r["task"] == task and r["seed"] == 0
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the static surrogate fitted on other ArmParams: the point here
        scores = evaluate_task(make(name), task)  # a paper task: the same episode in every suite
    assert {k: scores[k] for k in SCORED} == {k: row[k] for k in SCORED}


def test_physics_plant_short_circle_in_every_action_mode():
    """On the physics plant, a kinematic model tracks the first second of the circle within a few mm,
    in every action mode, with the same pulley moves (the QP's 20 rad/s^2 bound is the env's
    accel_limit, so acceleration mode realises the same moves)."""
    out = {}
    for mode in ("rate", "position", "acceleration"):
        env = gym.make("CDRA-Circle-v0", action_mode=mode)
        ep = run_episode(env, make_default(surrogate=KinematicStatic()), seed=0, max_steps=200)
        out[mode] = ep
        assert ep.metrics()["max_error_mm"] < 3.0
    for mode in ("position", "acceleration"):
        np.testing.assert_allclose(out["rate"].pulley_angles, out[mode].pulley_angles, atol=1e-5)


@pytest.mark.parametrize("overrides", [{"accel_bound": None}, {"accel_bound": 30.0}])
def test_acceleration_mode_needs_the_accel_bound_within_the_envs_limit(overrides):
    env = gym.make("CDRA-Circle-v0", action_mode="acceleration")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="accel_bound"):
        make_default(surrogate=KinematicStatic(), **overrides).reset(env)


# ----------------------------------------------------------------------------- the surrogate plant


def _action_sequence(rng: np.random.Generator, n: int = 120) -> np.ndarray:
    """Full actions long enough to reach the rate limit and the pulley range, then random ones."""
    first = np.tile([1.0, -1.0, 0.5], (n // 3, 1))
    return np.vstack([first, rng.uniform(-1.2, 1.2, (n - len(first), 3))])


@pytest.mark.parametrize("mode", ["rate", "position", "acceleration"])
def test_surrogate_plant_moves_the_pulleys_as_the_physics_env(mode):
    """The same actions give the same pulley angles on both plants, in every mode (acceleration mode
    used to run as position mode on the surrogate plant), and the observation stays in its space."""
    p = ArmParams()
    # an acceleration limit high enough that the pulleys reach their rate limit and range
    physics = gym.make("CDRA-Circle-v0", action_mode=mode, accel_limit=1000.0).unwrapped
    surrogate = surrogate_env(KinematicStatic(p), physics.reference, params=p, action_mode=mode, accel_limit=1000.0)
    _, info_p = physics.reset(seed=0)
    obs, info_s = surrogate.reset(seed=0)
    np.testing.assert_array_equal(info_s["pulley_angles"], info_p["pulley_angles"])
    joints = slice(*observation_layout(surrogate.preview_length)["joint_angles"].indices(obs.size)[:2])
    largest, fastest = 0.0, 0.0
    for a in _action_sequence(np.random.default_rng(0)):
        before = info_p["pulley_angles"]
        _, _, _, _, info_p = physics.step(a)
        largest = max(largest, np.abs(info_p["pulley_angles"]).max())
        fastest = max(fastest, np.abs(info_p["pulley_angles"] - before).max())
        obs, reward, _, _, info_s = surrogate.step(a)
        np.testing.assert_allclose(info_s["pulley_angles"], info_p["pulley_angles"], rtol=0, atol=1e-12)
        assert surrogate.observation_space.contains(obs)
        assert np.all(obs[joints] == 0) and np.all(np.isnan(info_s["joint_angles"]))
        assert reward == info_s["reward_track"] + info_s["reward_smooth"]
    np.testing.assert_allclose(info_s["ee_pos"], KinematicStatic(p).predict(info_s["pulley_angles"]))
    assert largest == pytest.approx(p.pulley_range) and fastest == pytest.approx(p.pulley_rate_limit)


def test_dynamic_surrogate_plant_starts_at_rest():
    m = np.array([[0.2, -0.4, 0.1], [0.9, 0.5, 0.3]])
    model = LinearNARX(0.6, m, np.array([0.5, 0.0]))
    ref = _constant_reference(np.array([1.6, 0.0]), np.array([1.5, 0.1]), 50)
    env = surrogate_env(model, ref, action_mode="acceleration")
    _, info = env.reset(seed=0)
    y0 = info["ee_pos"]
    np.testing.assert_allclose(model.step(y0[None], np.tile(info["pulley_angles"], (2, 1))), y0, atol=1e-12)
    _, _, _, _, info = env.step(np.zeros(3))
    np.testing.assert_allclose(info["ee_pos"], y0, atol=1e-12)  # held inputs: it stays at rest


def test_surrogate_plant_env_passes_gymnasiums_passive_checks():
    """Spaces, reset and step outputs as Gymnasium checks them (check_env itself compares infos with
    ==, which the NaN of unmodelled states never passes)."""
    from gymnasium.utils import passive_env_checker as checker

    ref = _constant_reference(np.array([1.6, 0.0]), np.array([1.5, 0.1]), 50)
    env = surrogate_env(KinematicStatic(), ref, action_mode="acceleration")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checkers warn, about an observation out of its space say
        checker.env_reset_passive_checker(env, seed=0)
        for _ in range(5):
            checker.env_step_passive_checker(env, env.action_space.sample())


def test_surrogate_plant_env_checks_its_surrogate():
    with pytest.raises(ValueError, match="kind"):
        surrogate_env(object(), np.zeros((3, 2)) + [1.5, 0.0])


def test_agent_rejects_a_non_cdra_env():
    with pytest.raises(ValueError, match="CDRA env"):
        make_default(surrogate=KinematicStatic()).reset(gym.make("CartPole-v1"))


# ----------------------------------------------------------------------------- CLI


def test_cli_end_to_end(tmp_path):
    from agents.nn_mpc.cli import main

    out = tmp_path / "run"
    assert main(["--task", "rhombus", "--steps", "40", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("mse", "rmse_mm", "max_error_mm", "step_ms_median", "step_ms_p99", "solver_failures"):
        assert key in metrics and math.isfinite(metrics[key])
    assert metrics["steps"] == 40
    for fig in ("trajectory.png", "error.png", "pulleys.png"):
        assert (out / fig).stat().st_size > 1000


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--seed", "-1"], "--seed"),
        (["--surrogate", "missing.pt"], "missing.pt"),
        (["--surrogate", "missing"], "missing.pt"),
        (["--param", "payload_mass=-1"], "payload_mass"),
        (["--param", "substeps=1001"], "--param"),  # accepted, then refused by the plant when the env was made
        (["--steps", "0"], "--steps"),
    ],
)
def test_cli_refuses_a_bad_flag_before_any_work(tmp_path, capsys, monkeypatch, flags, named):
    from agents.nn_mpc import cli

    def no_work(*args, **kwargs):
        raise AssertionError("the closed loop started before its flags were checked")

    monkeypatch.setattr(cli, "run", no_work)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        cli.main(["--task", "rhombus", "--steps", "5", "--out", str(out), *flags])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert named in err and "missing.json" not in err
    assert not out.exists()


# ---------------------------------------------------------------------------- changed plants
def test_estimator_gain_follows_the_slowest_cable_mode():
    cfg = MPCConfig()
    stiff = ArmParams()  # the paper's overdamped cable settles in ~10 ms: the cap holds
    soft = ArmParams(cable_stiffness=50.0, cable_damping=0.1036)  # link A's damping ratio 0.1
    assert cfg.estimator_gain(stiff) == cfg.max_disturbance_gain
    assert soft.slow_cable_rate < 1.0  # rings for seconds
    assert cfg.estimator_gain(soft) == pytest.approx(0.5 * soft.slow_cable_rate * soft.control_dt)
    assert cfg.estimator_gain([stiff, soft]) == cfg.estimator_gain(soft)  # the slowest plant sets it
    assert MPCConfig(disturbance_gain=0.2).estimator_gain(soft) == 0.2
    with pytest.raises(ValueError, match="fallback_error"):
        MPCConfig(fallback_error=0.0)


def test_a_randomised_env_sets_the_gain_by_the_slowest_corner_of_its_box():
    env = gym.make("CDRA-Circle-v0", randomize={"cable_damping": (0.5, 1e3)}, params={"cable_stiffness": 50.0})
    env.reset(seed=0)
    agent = make_default()
    agent.reset(env)
    corners = [ArmParams(cable_stiffness=50.0, cable_damping=c) for c in (0.5, 1e3)]
    gains = [MPCConfig().estimator_gain(p) for p in corners]
    # the slowest corner sets it: here the heavily damped one, which creeps (slow root ~ k / c)
    assert agent.active.disturbance_gain == pytest.approx(min(gains)) and gains[1] < gains[0]


def test_a_soft_cable_no_longer_drives_the_arm_away():
    """k = 50 N m/rad, c = 0.5: with the former fixed estimator gain 0.1 the loop rang up to 467 mm
    RMS on the rhombus (MSE 0.11 m^2) while ik-pi tracked to 3.8 mm."""
    env = gym.make("CDRA-Rhombus-v0", params={"cable_stiffness": 50.0, "cable_damping": 0.5})
    agent = make_default()
    ep = run_episode(env, agent, seed=0)
    assert ep.metrics()["mse"] < 1e-4
    assert agent.stats()["fallback_step"] is None  # tracked by the MPC itself, not the safeguard


def test_the_safeguard_hands_a_diverging_loop_to_ik_pi():
    params = {"cable_stiffness": 50.0, "cable_damping": 0.5}
    mse = {}
    for fallback in (None, 0.2):
        env = gym.make("CDRA-Circle-v0", params=params)
        agent = make_default(disturbance_gain=0.1, fallback_error=fallback)  # the former, diverging gain
        ep = run_episode(env, agent, seed=0, max_steps=1500)
        mse[fallback] = ep.metrics()["mse"]
        if fallback is not None:
            step = agent.stats()["fallback_step"]
            assert step is not None
            du = np.diff(ep.pulley_angles[step:], axis=0)
            assert np.abs(np.diff(du, axis=0)).max() <= MPCConfig().accel_bound * 0.005**2 + 1e-9  # no jerk
    assert mse[0.2] < 0.5 * mse[None]


def test_holding_offset_is_the_change_of_backlash_and_stretch():
    from agents.nn_mpc.controller import holding_offset

    fitted = ArmParams()
    q = np.array([0.2, -0.3, 0.1])
    np.testing.assert_allclose(holding_offset(q, fitted, fitted), 0.0, atol=1e-15)
    wider = fitted.replace(backlash=np.pi / 2)
    # every link rests below its pulley (gravity pulls it down): a wider deadband turns each pulley
    # further by half the change, the same way as holding_pulley_angles does
    np.testing.assert_allclose(
        holding_offset(q, wider, fitted), holding_pulley_angles(q, wider) - holding_pulley_angles(q, fitted), atol=1e-4
    )
    soft = fitted.replace(cable_stiffness=50.0, cable_damping=0.5, payload_mass=0.5)
    stretch = np.abs(gravity_torques(q, soft)) / 50.0 - np.abs(gravity_torques(q, fitted)) / fitted.cable_stiffness
    np.testing.assert_allclose(np.abs(holding_offset(q, soft, fitted)), stretch, rtol=1e-9)
    horizontal = fitted.replace(gravity=0.0)  # no load: the fitted plant's side, only its stretch gone
    unstretched = np.abs(gravity_torques(q, fitted)) / fitted.cable_stiffness
    np.testing.assert_allclose(np.abs(holding_offset(q, horizontal, fitted)), unstretched, rtol=1e-9)


def test_a_wider_backlash_with_a_soft_loaded_cable_is_tracked():
    """The corner of the robustness sweep that the disturbance estimator alone missed (rhombus MSE
    1.2e-3 against ik-pi's 1.3e-4): a soft, lightly damped cable, a 0.5 kg payload, backlash pi/2."""
    moment = ArmParams(payload_mass=0.5).payload_link_moment
    params = {"cable_stiffness": 50.0, "cable_damping": 0.1 * 2 * math.sqrt(50.0 * moment), "payload_mass": 0.5}
    params["backlash"] = math.pi / 2
    env = gym.make("CDRA-Circle-v0", params=params)
    ep = run_episode(env, make_default(), seed=0, max_steps=2000)
    off = run_episode(
        gym.make("CDRA-Circle-v0", params=params), make_default(params_shift=False), seed=0, max_steps=2000
    )
    assert ep.metrics()["mse"] < 0.5 * off.metrics()["mse"]


# ----------------------------------------------------------------------------- the report's CLIs
def _files(root):
    """Every file under ``root`` with its bytes' hash (what a run may not change)."""
    import hashlib

    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in root.rglob("*") if p.is_file()
    }


def _copy_page(tmp_path):
    import shutil

    docs = tmp_path / "docs"
    shutil.copytree(FIG_DIR, docs / "mpc")
    shutil.copy(FIG_DIR.parent / "mpc.md", docs / "mpc.md")
    return docs


class Killed(Exception):
    """Stands for a run stopped half-way."""


def test_a_failed_mpc_report_leaves_the_page_and_its_data_as_they_were(tmp_path, monkeypatch):
    from benchmarks import mpc_report

    docs = _copy_page(tmp_path)
    before, published = _files(docs), _files(FIG_DIR.parent)
    real, runs = mpc_report._run, []

    def one_loop_then_killed(*args, **kwargs):
        if runs:
            raise Killed
        runs.append(args[4])  # the first loop draws its figures (rhombus_physics_default)
        return real(*args, **kwargs)

    def stub_figures(episode, out, title="", u_bounds=None):  # matplotlib's seconds spared; where they go is the point
        out.mkdir(parents=True, exist_ok=True)
        for name in ("trajectory", "error", "pulleys"):
            (out / f"{name}.png").write_bytes(b"drawn")

    monkeypatch.setattr(mpc_report, "_run", one_loop_then_killed)
    monkeypatch.setattr("agents.nn_mpc.run.episode_figures", stub_figures)
    with pytest.raises(Killed):
        mpc_report.main(["--doc", str(docs / "mpc.md"), "--steps", "3", "--tracks", "1", "--skip-robustness"])
    assert runs == ["rhombus_physics_default"]
    assert _files(docs) == before
    assert _files(FIG_DIR.parent) == published


def test_mpc_report_renders_from_the_data_beside_its_doc(tmp_path):
    from benchmarks import mpc_report

    docs = _copy_page(tmp_path)
    path = docs / "mpc" / "results.json"
    res = json.loads(path.read_text())
    res["track"]["0"]["max_error_mm"] = 987.6
    path.write_text(json.dumps(res))
    published = _files(FIG_DIR.parent)
    assert mpc_report.main(["--render-only", "--doc", str(docs / "mpc.md")]) == 0
    assert "| 0 | " in (text := (docs / "mpc.md").read_text()) and "987.6" in text
    assert text == render_page(docs)
    assert _files(FIG_DIR.parent) == published


def test_mpc_speed_writes_its_data_beside_its_doc_only(tmp_path, monkeypatch):
    from benchmarks import mpc_speed

    data = json.loads((FIG_DIR / mpc_speed.DATA_NAME).read_text())
    data["steps"] = 7
    monkeypatch.setattr(mpc_speed, "measure", lambda tasks, steps: data)
    published = _files(FIG_DIR.parent)
    doc = tmp_path / "page" / "mpc.md"
    assert mpc_speed.main(["--doc", str(doc)]) == 0
    assert json.loads((tmp_path / "page" / "mpc" / mpc_speed.DATA_NAME).read_text()) == data
    assert "for 7 steps" in doc.read_text()
    assert _files(FIG_DIR.parent) == published
    assert sorted(p.name for p in doc.parent.rglob("*")) == ["mpc", "mpc.md", mpc_speed.DATA_NAME]


@pytest.mark.parametrize(
    ("module", "flags", "named"),
    [
        ("mpc_report", ["--tracks", "-1"], "--tracks"),
        ("mpc_report", ["--tracks", "0"], "--tracks"),
        ("mpc_report", ["--steps", "0"], "--steps"),
        ("mpc_report", ["--doc", "{tmp}"], "--doc"),
        ("mpc_report", ["--doc", "{tmp}/mpc.md", "--only-horizontal"], "--only-horizontal"),
        ("mpc_report", ["--doc", "{tmp}/mpc.md", "--render-only"], "--render-only"),
        ("mpc_speed", ["--steps", "0"], "--steps"),
        ("mpc_speed", ["--doc", "{tmp}"], "--doc"),
        ("mpc_speed", ["--doc", "{tmp}/mpc.md", "--render-only"], "--render-only"),
    ],
)
def test_the_report_clis_refuse_a_bad_flag_before_any_work(tmp_path, capsys, monkeypatch, module, flags, named):
    import importlib

    import agents.surrogates

    def no_work(*args, **kwargs):
        raise AssertionError("the measurement started before the flags were checked")

    monkeypatch.setattr(agents.surrogates, "load_surrogate", no_work)
    published = _files(FIG_DIR.parent)
    with pytest.raises(SystemExit) as exc:
        importlib.import_module(f"benchmarks.{module}").main([f.format(tmp=tmp_path) for f in flags])
    assert exc.value.code == 2
    assert named in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [] and _files(FIG_DIR.parent) == published


@pytest.mark.slow
def test_a_killed_mpc_report_leaves_the_page_and_its_data_as_they_were(tmp_path):
    import os
    import subprocess
    import sys
    import time

    docs = _copy_page(tmp_path)
    before, published = _files(docs), _files(FIG_DIR.parent)
    scratch = tmp_path / "scratch"  # the run's temporary directory, where its figures are drawn
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch), "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "benchmarks.mpc_report", "--doc", str(docs / "mpc.md"), "--steps", "3"]
    proc = subprocess.Popen(cmd, cwd=FIG_DIR.parents[1], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 600
        while len(list(scratch.rglob("*.png"))) < 6:  # two loops' figures drawn, the run going on
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "no figures drawn in 10 minutes"
            time.sleep(0.2)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -9
    assert _files(docs) == before
    assert _files(FIG_DIR.parent) == published
