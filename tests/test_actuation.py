"""What an action does: cdra_gym.physics.actuation against its own inverse, the plant and the envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cdra_gym  # noqa: F401  (registers the envs)
from cdra_gym.physics import (
    ACTION_MODES,
    ArmParams,
    ArmSim,
    Plant,
    action_for,
    pulley_targets,
    realised_pulley_angles,
)

PARAMS = (ArmParams(), ArmParams(pulley_range=2.0, pulley_rate_limit=0.05, control_dt=0.01))


def _states(rng: np.random.Generator, p: ArmParams, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random actions, pulley angles (some on the range) and speeds (some at the rate limit)."""
    actions = rng.uniform(-1.3, 1.3, (n, 3))
    angles = rng.uniform(-p.pulley_range, p.pulley_range, (n, 3))
    angles[: n // 4, 0] = p.pulley_range
    speeds = rng.uniform(-p.pulley_max_speed, p.pulley_max_speed, (n, 3))
    speeds[: n // 4, 1] = p.pulley_max_speed
    return actions, angles, speeds


@pytest.mark.parametrize("p", PARAMS, ids=["table1", "other"])
@pytest.mark.parametrize("mode", ACTION_MODES)
def test_inverse_map_round_trips_within_the_clipping(mode, p):
    """action -> targets -> realised angles -> action: the second action realises the same angles,
    and equals the first wherever no clipping was active."""
    rng = np.random.default_rng(0)
    limit = 7.0
    for a, u, w in zip(*_states(rng, p, 400), strict=True):
        target = pulley_targets(a, mode, u, w, p, limit)
        realised = realised_pulley_angles(target, u, p)
        back = action_for(realised, mode, u, w, p, limit)
        assert np.all(np.abs(back) <= 1.0)
        again = realised_pulley_angles(pulley_targets(back, mode, u, w, p, limit), u, p)
        np.testing.assert_allclose(again, realised, rtol=0, atol=1e-12)
        unclipped = (np.abs(a) < 1) & (np.abs(target) < p.pulley_range) & (np.abs(target - u) < p.pulley_rate_limit)
        if mode == "acceleration":
            unclipped &= np.abs(w + a * limit * p.control_dt) < p.pulley_max_speed
        np.testing.assert_allclose(back[unclipped], a[unclipped], rtol=0, atol=1e-9)


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_action_for_reaches_the_nearest_reachable_angles(mode):
    """Desired angles out of reach: the realised ones are the reachable ones closest to them."""
    p = ArmParams()
    u, w = np.array([0.0, 3.0, -1.0]), np.zeros(3)
    desired = u + np.array([0.05, 1.0, -1.0])  # within one step, past the range, beyond the rate
    realised = realised_pulley_angles(pulley_targets(action_for(desired, mode, u, w, p), mode, u, w, p), u, p)
    reach = {"acceleration": 20.0 * p.control_dt**2}.get(mode, p.pulley_rate_limit)
    expected = np.clip(np.clip(desired, -p.pulley_range, p.pulley_range), u - reach, u + reach)
    np.testing.assert_allclose(realised, expected, atol=1e-12)


def test_arm_sim_moves_the_pulleys_as_the_clipping_rule_says():
    p = ArmParams()
    sim = ArmSim(p)
    assert isinstance(sim, Plant)
    rng = np.random.default_rng(1)
    u = sim.state().pulley_angles
    for target in rng.uniform(-4.0, 4.0, (30, 3)):
        expected = realised_pulley_angles(target, u, p)
        u = sim.step(target).pulley_angles
        np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_env_action_for_moves_the_pulleys_there(mode):
    """env.action_for(angles) is the action that realises reachable angles on the next step."""
    env = gym.make("CDRA-Circle-v0", action_mode=mode).unwrapped
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(2)
    for k in range(60):
        a = np.ones(3) if k < 20 else rng.uniform(-1, 1, 3)  # a speed built up, then anything
        desired = realised_pulley_angles(env.pulley_targets_for(a), info["pulley_angles"], env.params)
        action = env.action_for(desired)
        assert env.action_space.contains(action)
        _, _, _, _, info = env.step(action)
        np.testing.assert_allclose(info["pulley_angles"], desired, rtol=0, atol=1e-6)


def test_env_action_maps_need_a_reset():
    env = gym.make("CDRA-Circle-v0").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.action_for(np.zeros(3))
    with pytest.raises(RuntimeError, match="reset"):
        env.pulley_targets_for(np.zeros(3))


def test_unknown_action_mode_is_named():
    with pytest.raises(ValueError, match="torque"):
        pulley_targets(np.zeros(3), "torque", np.zeros(3), np.zeros(3), ArmParams())
    with pytest.raises(ValueError, match="torque"):
        action_for(np.zeros(3), "torque", np.zeros(3), np.zeros(3), ArmParams())
