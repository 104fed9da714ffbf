"""The safety figures in info (joint_on_stop, cable_slack, cable_at_slip) and their episode totals."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cdra_gym  # noqa: F401 -- registers the envs
from cdra_gym import ArmParams
from cdra_gym.evaluation import Episode

SAFETY_KEYS = ("joint_on_stop", "cable_slack", "cable_at_slip")


def _steps(env, actions):
    infos = []
    for a in actions:
        *_, info = env.step(np.asarray(a, dtype=float))
        infos.append(info)
    return infos


def test_held_arm_under_gravity_keeps_every_cable_loaded():
    # gravity loads one side of each deadband; the other side is slack, the cable as a whole is not
    env = gym.make("CDRA-Rhombus-v0")
    _, info = env.reset(seed=0)
    assert info["cable_slack"].all()  # no step yet: no cable has pulled (tension 0)
    for info in _steps(env, [np.zeros(3)] * 200):
        for key in SAFETY_KEYS:
            assert info[key].dtype == bool and info[key].shape == (3,)
        assert not info["cable_slack"].any() and not info["cable_at_slip"].any()
        assert not info["joint_on_stop"].any()
        assert np.all(info["cable_tension"] > 0)


def test_a_pulley_reversing_inside_the_deadband_leaves_its_cable_slack():
    p = ArmParams(gravity=0.0)
    env = gym.make("CDRA-Rhombus-v0", params={"gravity": 0.0}).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    # back and forth in steps of a third of the rate limit: the pulleys keep reversing
    infos = _steps(env, rng.choice([-1 / 3, 1 / 3], size=(400, 3)))
    slack = np.array([i["cable_slack"] for i in infos])
    tension = np.array([i["cable_tension"] for i in infos])
    deflection = np.array([i["pulley_angles"] - i["link_angles"] for i in infos])
    np.testing.assert_array_equal(slack, tension == 0)
    # a cable well inside its deadband cannot pull within a step; one on its edge may
    inside = np.abs(deflection) < p.backlash / 2 - 0.05
    assert inside.mean() > 0.2 and slack[inside].all()
    assert (~slack).any()


def test_a_joint_driven_into_its_stop_is_on_its_stop():
    env = gym.make("CDRA-Rhombus-v0").unwrapped
    env.reset(seed=0)
    lim = env.params.joint_limit
    infos = _steps(env, [[1.0, 0.0, 0.0]] * 60)  # pulley C runs up at its rate limit
    q = np.array([i["joint_angles"] for i in infos])
    on = np.array([i["joint_on_stop"] for i in infos])
    assert on[-1, 0] and not on[0].any()
    assert on[q[:, 0] >= lim - 1e-9, 0].all()
    # or its stop pushed in the step's last pymunk step: it ends on it or just bouncing off
    assert np.all(q[on[:, 0], 0] > lim - 0.01) and on[:, 0].sum() > 40
    assert not on[:, 1:].any()


def test_a_fast_move_makes_a_weak_cable_slip():
    # cable C holds the arm's weight (9.81 N at home) below its 15 N slip tension; a pulley that
    # jumps to its rate limit accelerates the arm through it and slips
    env = gym.make("CDRA-Rhombus-v0", params={"cable_max_tension": 15.0}).unwrapped
    env.reset(seed=0)
    held = _steps(env, [np.zeros(3)] * 50)
    assert not any(i["cable_at_slip"].any() for i in held)
    fast = _steps(env, [[1.0, 0.0, 0.0]] * 10)
    slip = np.array([i["cable_at_slip"] for i in fast])
    tension = np.abs([i["cable_tension"] for i in fast])
    assert slip[:, 0].any()
    np.testing.assert_allclose(tension[slip], 15.0, rtol=1e-9)
    assert np.all(tension[~slip] < 15.0)


def test_episode_metrics_add_up_the_time_with_each_flag():
    t = np.arange(6) * 0.005
    flags = np.zeros((6, 3), dtype=bool)
    flags[[0, 2, 3], 1] = True  # step 0 (the start) is not counted
    flags[3, 2] = True
    ep = Episode(
        time=t,
        ee_pos=np.zeros((6, 2)),
        ref_pos=np.zeros((6, 2)),
        pulley_angles=np.zeros((6, 3)),
        joint_angles=np.zeros((6, 3)),
        cable_tension=np.zeros((6, 3)),
        actions=np.zeros((5, 3)),
        step_ms=np.zeros(5),
        joint_on_stop=flags,
        cable_slack=np.zeros((6, 3), dtype=bool),
        cable_at_slip=np.ones((6, 3), dtype=bool),
    )
    m = ep.metrics()
    assert m["time_on_stop_s"] == pytest.approx(2 * 0.005)
    assert m["time_slack_s"] == 0.0
    assert m["time_at_slip_s"] == pytest.approx(5 * 0.005)


def test_run_episode_records_the_flags():
    import agents
    from cdra_gym.evaluation import run_episode

    ep = run_episode(gym.make("CDRA-Rhombus-v0", params={"cable_max_tension": 15.0}), agents.make("ik-pi"), seed=0)
    m = ep.metrics()
    # the rhombus's left vertex has every joint on its stop (docs/physics.md, "Workspace")
    assert m["time_on_stop_s"] > 0 and m["time_at_slip_s"] > 0
    assert m["time_on_stop_s"] == np.diff(ep.time)[ep.joint_on_stop[1:].any(axis=1)].sum()


class _Static:
    kind = "static"

    def predict(self, u):
        return np.array([1.6, 0.0])


def test_a_surrogate_plant_reports_no_safety_events():
    from agents.nn_mpc.plant import surrogate_env

    env = surrogate_env(_Static(), np.tile([1.6, 0.0], (20, 1)))
    _, info = env.reset(seed=0)
    *_, info = env.step(np.ones(3))
    for key in SAFETY_KEYS:
        assert info[key].dtype == bool and not info[key].any()
