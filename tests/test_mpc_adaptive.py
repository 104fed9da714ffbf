"""The adaptive NN-MPC and ik-bc (agents.nn_mpc.adaptive) and their estimator: convergence on a
fixed plant, blindness to the env's parameters, a short closed loop, the benchmark's CLI."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
import cdra_gym  # noqa: F401
from agents.nn_mpc.adaptive import AdaptiveBacklashAgent, AdaptiveMPCAgent, known_params
from agents.nn_mpc.estimator import ESTIMATED_FIELDS, CableEstimator, EstimatorConfig
from cdra_gym.evaluation import run_episode
from cdra_gym.physics import ArmParams

PLANT = {"payload_mass": 0.3, "cable_stiffness": 2000.0, "cable_damping": 50.0, "backlash": 0.6}
REPO = Path(__file__).resolve().parents[1]


def test_estimator_converges_on_a_fixed_plant_where_motion_excites_it():
    """ik-bc drives the rhombus on a soft cable with a payload (the loads move, the cables stretch
    by 1e-3 rad: enough to see); the estimator, fed the measurements alone, finds the plant within
    2 s: backlash within 10%, payload within 0.05 kg, stiffness within 20%."""
    env = gym.make("CDRA-Rhombus-v0", params=PLANT)
    obs, info = env.reset(seed=0)
    law = agents.make("ik-bc")
    law.reset(env)
    est = CableEstimator(ArmParams())  # the paper's plant as the prior: every estimated field wrong
    for _ in range(400):
        e = est.update(info)
        obs, *_, info = env.step(law.act(obs, info))
    assert np.all(np.abs(e.backlash - PLANT["backlash"]) <= 0.1 * PLANT["backlash"])
    assert abs(e.payload_mass - PLANT["payload_mass"]) <= 0.05
    assert abs(e.cable_stiffness / PLANT["cable_stiffness"] - 1) <= 0.2
    assert len(est.history) == 400


def test_the_swinging_soft_cable_is_not_read_as_payload():
    """The SoftCable preset (k = 50 N m/rad, no payload) swung by the pulleys at 1 Hz for 4 s (no
    joint reaches its stop): fed the same measurements, the estimator whose law carries the links'
    inertia keeps the payload under 0.05 kg, ends at 0 and finds the stiffness within 5%; the static
    balance alone (``inertia=False``) reads the swing as more than 0.1 kg of payload and a cable
    less than half as stiff."""
    env = gym.make("CDRA-Rhombus-SoftCable-v0")
    obs, info = env.reset(seed=0)
    prior = ArmParams(cable_stiffness=50.0, cable_damping=0.05)  # the world's cable; a payload to find
    dynamic, static = CableEstimator(prior), CableEstimator(prior, EstimatorConfig(inertia=False))
    for t in range(800):
        dynamic.update(info)
        static.update(info)
        action = 0.05 * np.sin(2 * np.pi * 1.0 * t * env.unwrapped.params.control_dt + np.array([0.0, 1.0, 2.0]))
        obs, *_, info = env.step(action.astype(np.float32))
        assert not info["joint_on_stop"].any()
    payload = np.array([e.payload_mass for e in dynamic.history])
    assert payload.max() < 0.05 and payload[-1] < 0.01
    assert abs(dynamic.estimate.cable_stiffness / 50.0 - 1) < 0.05
    assert max(e.payload_mass for e in static.history) > 0.1 and static.estimate.cable_stiffness < 25.0


def _estimate_under_ik_bc(params: dict, steps: int, prior: ArmParams | None = None) -> CableEstimator:
    env = gym.make("CDRA-Rhombus-v0", params=params)
    obs, info = env.reset(seed=0)
    law = agents.make("ik-bc")
    law.reset(env)
    est = CableEstimator(prior or ArmParams())
    for _ in range(steps):
        est.update(info)
        obs, *_, info = env.step(law.act(obs, info))
    return est


def test_a_heavily_damped_soft_cable_is_found_on_a_plant_that_resolves_its_damper():
    """The Randomized box's soft, heavily damped corner (k = c = 1e3: the stretch lags the load by
    c/k = 1 s) with 0.5 kg, on a plant stepped finely enough to follow the damper's force (20 pymunk
    steps): the payload within 0.05 kg and the damping within 30% after 5 s of the rhombus, from the
    paper's plant as the prior (c/k = 0.01 s)."""
    plant = {"payload_mass": 0.5, "cable_stiffness": 1e3, "cable_damping": 1e3, "backlash": 0.0, "substeps": 20}
    e = _estimate_under_ik_bc(plant, 1000).estimate
    assert abs(e.payload_mass - 0.5) <= 0.05
    assert abs(e.cable_damping / 1e3 - 1) <= 0.3


def test_the_payload_s_posterior_sd_tells_where_the_motion_excites_it():
    """After the same 5 s of the rhombus the payload's posterior sd is under the box's 0.5 kg on a
    soft cable (its stretch shows the payload; the estimate is within 0.05 kg) and above it, more
    than ten times the soft cable's, on the paper's stiff cable (0.5 kg stretches it by 2e-5 rad,
    within the regression's misfit)."""
    soft = _estimate_under_ik_bc({**PLANT, "payload_mass": 0.5, "cable_stiffness": 1e3}, 1000).estimate
    stiff = _estimate_under_ik_bc({"payload_mass": 0.5}, 1000).estimate
    assert soft.payload_sd < 0.5 and abs(soft.payload_mass - 0.5) <= 0.05
    assert stiff.payload_sd > max(0.5, 10 * soft.payload_sd)
    assert all(np.isfinite(h.payload_sd) for h in _estimate_under_ik_bc(PLANT, 5).history)


def test_the_plant_s_cable_follows_the_continuous_law_closer_on_a_finer_step():
    """docs/physics.md ("What it gives up"): with the paper's damping (c = 1e3) on a soft cable, the
    plant's cable torque at the default 2 pymunk steps departs from k e + c de/dt by a few percent of
    the load; at 20 steps by a fifth of that or less (``cable_law_residual``, 1 s of ik-bc's rhombus)."""
    from benchmarks.mpc_adaptive import cable_law_residual

    plant = {"payload_mass": 0.5, "cable_stiffness": 1e3, "cable_damping": 1e3, "backlash": 0.0}
    res = {}
    for steps in (2, 20):
        env = gym.make("CDRA-Rhombus-v0", params={**plant, "substeps": steps})
        ep = run_episode(env, agents.make("ik-bc"), seed=0, max_steps=200)
        res[steps] = cable_law_residual(ep, env.unwrapped.params)
        assert res[steps]["steps"] > 150 and 1.0 < res[steps]["median_torque_n_m"] < 4.0
    assert res[2]["median_abs_n_m"] > 0.01 * res[2]["median_torque_n_m"]
    assert res[20]["median_abs_n_m"] < 0.2 * res[2]["median_abs_n_m"]


def test_estimator_reads_the_backlash_from_the_first_measurement():
    env = gym.make("CDRA-Circle-v0", params={"backlash": 1.2})
    _, info = env.reset(seed=0)
    e = CableEstimator(ArmParams()).update(info)
    np.testing.assert_allclose(e.backlash, 1.2, rtol=0.02)


def test_estimator_config_is_checked():
    with pytest.raises(ValueError, match="noise"):
        EstimatorConfig(noise=0.0)
    with pytest.raises(ValueError, match="settle_steps"):
        EstimatorConfig(settle_steps=-1)


# ----------------------------------------------------------------------------- blind to the draw
class _Hidden(RuntimeError):
    pass


class _GuardedParams:
    """base_params whose estimated fields cannot be read."""

    def __init__(self, params: ArmParams) -> None:
        self._p = params

    def __getattr__(self, name: str):
        if name in ESTIMATED_FIELDS:
            raise _Hidden(f"the agent read base_params.{name}")
        return getattr(self._p, name)


class _GuardedEnv:
    """The unwrapped env with its drawn params hidden (a real arm's controller cannot read them)."""

    def __init__(self, env) -> None:
        self._env = env

    def __getattr__(self, name: str):
        if name == "params":
            raise _Hidden("the agent read env.params")
        if name == "base_params":
            return _GuardedParams(self._env.base_params)
        return getattr(self._env, name)

    @property
    def unwrapped(self):
        return self


class _Guard(gym.Wrapper):
    @property
    def unwrapped(self):
        return _GuardedEnv(self.env.unwrapped)


@pytest.mark.parametrize("name", ["nn-mpc-adaptive", "ik-bc-adaptive"])
def test_the_adaptive_agents_never_read_the_drawn_params(name):
    env = _Guard(gym.make("CDRA-Rhombus-Randomized-v0"))
    with pytest.raises(_Hidden):  # the guard works
        _ = env.unwrapped.params
    agent = agents.make(name)
    ep = run_episode(env, agent, seed=3, max_steps=30)
    assert np.all(np.isfinite(ep.ee_pos))


def test_known_params_take_the_box_centre_not_the_draw():
    env = gym.make("CDRA-Rhombus-Randomized-v0")
    env.reset(seed=0)
    p = known_params(env)
    drawn = env.unwrapped.params
    assert p.payload_mass == 0.25 and p.backlash == pytest.approx(np.pi / 4)
    assert p.cable_stiffness == pytest.approx(1e4) and p.cable_damping == pytest.approx(100.0)
    assert p.payload_mass != drawn.payload_mass
    assert p.link_length == drawn.link_length and p.gravity == drawn.gravity


def test_known_params_take_a_fixed_world_s_configured_cable_and_an_explicit_prior():
    env = gym.make("CDRA-Circle-SoftCable-v0")
    env.reset(seed=0)
    assert known_params(env).cable_stiffness == 50.0
    assert known_params(env, {"cable_stiffness": 1e5}).cable_stiffness == 1e5


# ----------------------------------------------------------------------------- closed loop
def test_a_short_closed_loop_on_a_randomized_plant():
    """nn-mpc-adaptive over the rhombus' first second in the Randomized world (env seed 0: payload
    0.32 kg, k 3.5e3, backlash 0.026 rad, where nn-mpc's nominal shift is 0.26 rad off): it tracks
    and its backlash and stiffness estimates land on the plant (the payload takes longer here:
    docs/mpc_adaptive.md)."""
    env = gym.make("CDRA-Rhombus-Randomized-v0")
    agent = AdaptiveMPCAgent()
    ep = run_episode(env, agent, seed=0, max_steps=200)
    p = env.unwrapped.params
    assert ep.metrics()["mse"] < 1e-5
    est = agent.estimator.estimate
    np.testing.assert_allclose(est.backlash, p.backlash, rtol=0.1)
    assert abs(est.cable_stiffness / p.cable_stiffness - 1) <= 0.3
    assert agent.stats()["fallback_step"] is None


def test_adaptive_ik_bc_tracks_a_fixed_soft_plant():
    env = gym.make("CDRA-Circle-v0", params=PLANT)
    agent = AdaptiveBacklashAgent()
    ep = run_episode(env, agent, seed=0, max_steps=300)
    assert ep.metrics()["mse"] < 1e-6
    assert len(agent.estimate_history) == 300


def test_the_shift_mode_is_checked():
    with pytest.raises(ValueError, match="shift"):
        AdaptiveMPCAgent(shift="bogus")


# ----------------------------------------------------------------------------- the benchmark
def test_cli_on_a_tiny_budget(tmp_path):
    from benchmarks import mpc_adaptive

    out = tmp_path / "adaptive"
    mpc_adaptive.main(["--budget", "tiny", "--sections", "track,corners,corners_fine", "--out", str(out)])
    corners = json.loads((out / "corners.json").read_text())
    assert corners["budget"]["name"] == "tiny"
    rec = corners["results"]["0|rhombus|nn-mpc-adaptive"]
    assert rec["steps"] == 40 and rec["estimates"]["t"][0] == 0.0
    assert rec["plant"]["pymunk_steps"] == 2 and rec["cable_law_residual"]["steps"] > 0
    fine = json.loads((out / "corners_fine.json").read_text())["results"]["0|rhombus|nn-mpc-adaptive"]
    assert fine["plant"]["pymunk_steps"] == mpc_adaptive.FINE_SUBSTEPS
    page = (out / "mpc_adaptive.md").read_text()
    assert "Fixed plants at the corners" in page and "CDRA-Track-Randomized-v0" in page
    assert "finer plant step" in page
    assert (out / "estimates.png").exists()
    mpc_adaptive.main(["--render-only", "--out", str(out)])
    assert (out / "mpc_adaptive.md").read_text() == page


@pytest.mark.slow
def test_cli_every_section_on_a_tiny_budget(tmp_path):
    from benchmarks import mpc_adaptive

    mpc_adaptive.main(["--budget", "tiny", "--out", str(tmp_path)])
    for section in mpc_adaptive.SECTIONS:
        assert (tmp_path / f"{section}.json").exists()


def test_the_committed_page_is_rendered_from_its_json():
    from benchmarks.reports.mpc_adaptive import render_page

    docs = REPO / "docs"
    if not (docs / "mpc" / "adaptive").is_dir():
        pytest.skip("no committed results")
    assert render_page(docs) == (docs / "mpc_adaptive.md").read_text()
