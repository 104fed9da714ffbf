"""Physics invariants of the plant: parameters, chain integrity, joint limits, backlash, statics, energy."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import cdra_gym  # noqa: F401
from cdra_gym.physics import ArmParams, ArmSim, kinematics

# ---------------------------------------------------------------- parameters


def test_defaults_are_the_papers_tables():
    p = ArmParams()
    assert (p.link_length, p.link_width, p.link_mass) == (0.4, 0.06, 0.1)
    assert (p.pulley_radius, p.pulley_mass, p.pulley_range) == (0.1, 0.1, math.pi)
    assert p.cable_radius == 0.004 and p.joint_limit == math.pi / 3
    assert (p.cable_stiffness, p.cable_damping, p.backlash) == (1e5, 1e3, math.pi / 3)
    assert (p.gravity, p.payload_mass, p.control_dt, p.pulley_rate_limit) == (9.81, 0.0, 0.005, math.pi / 16)
    assert p.home_ee == (1.6, 0.0)


@pytest.mark.parametrize(
    "field, value",
    [("link_mass", -0.1), ("backlash", -1.0), ("cable_stiffness", 0.0), ("gravity", math.nan), ("substeps", 0)],
)
def test_bad_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ArmParams(**{field: value})


def test_unknown_field_is_refused():
    with pytest.raises(ValueError, match="link_lenght"):
        ArmParams.from_any({"link_lenght": 0.5})


# ---------------------------------------------------------------- kinematics


def test_jacobian_matches_finite_differences():
    q = np.array([0.3, -0.5, 0.7])
    num = np.empty((2, 3))
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = 1e-6
        num[:, j] = (kinematics.forward_kinematics(q + dq) - kinematics.forward_kinematics(q - dq)) / 2e-6
    np.testing.assert_allclose(kinematics.jacobian(q), num, atol=1e-8)


def test_inverse_kinematics_round_trip_and_refuses_unreachable():
    for target in ([1.4, 0.4], [1.2, 0.0], [1.45, -0.15]):
        q = kinematics.inverse_kinematics(np.array(target))
        assert np.all(np.abs(q) <= ArmParams().joint_limit + 1e-12)
        np.testing.assert_allclose(kinematics.forward_kinematics(q), target, atol=1e-8)
    with pytest.raises(ValueError, match="outside the workspace"):
        kinematics.inverse_kinematics(np.array([3.0, 0.0]))


def test_inverse_kinematics_reaches_every_reachable_point():
    # points drawn as the forward kinematics of joint angles within the limits, up to the limits
    lim = ArmParams().joint_limit
    for q in np.random.default_rng(7).uniform(-lim, lim, (400, 3)):
        target = kinematics.forward_kinematics(q)
        reached = kinematics.forward_kinematics(kinematics.inverse_kinematics(target))
        np.testing.assert_allclose(reached, target, atol=1e-6)


# ---------------------------------------------------------------- chain integrity and limits


@pytest.mark.parametrize("mode", ["rate", "position"])
@pytest.mark.parametrize("gravity", [9.81, 0.0])
def test_chain_holds_under_adversarial_actions(mode, gravity):
    env = gym.make("CDRA-Rhombus-v0", action_mode=mode, params={"gravity": gravity}).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    lim = env.params.joint_limit
    worst_fk, worst_q = 0.0, 0.0
    for k in range(2400):
        phase = (k // 200) % 4
        if phase == 0:
            a = rng.uniform(-1, 1, 3)
        elif phase == 1:
            a = np.sign(rng.uniform(-1, 1, 3))  # bang-bang at the rate limit
        elif phase == 2:
            a = np.array([1.0, -1.0, 1.0])  # drive the joints into their stops
        else:
            a = np.array([-1.0, 1.0, -1.0]) if mode == "rate" else np.array([1.0, 1.0, 1.0])
        _, _, _, _, info = env.step(a)
        assert np.all(np.isfinite(info["ee_pos"])) and np.all(np.isfinite(info["joint_velocities"]))
        fk = kinematics.forward_kinematics(info["joint_angles"], env.params)
        worst_fk = max(worst_fk, float(np.linalg.norm(info["ee_pos"] - fk)))
        worst_q = max(worst_q, float(np.abs(info["joint_angles"]).max()))
        # the pivots coincide: each link's near end sits on the previous link's far end
        ends = env.sim.pivot_positions()
        assert np.linalg.norm(ends[0, 0] - [env.params.link_length, 0.0]) < 1e-4
        assert np.linalg.norm(ends[1:, 0] - ends[:-1, 1], axis=1).max() < 1e-4
    assert worst_fk < 1e-4, f"end effector {worst_fk * 1e3:.4f} mm from the FK of the joint angles"
    assert worst_q <= lim + math.radians(0.5), f"joint reached {worst_q:.4f} rad against a limit of {lim:.4f}"
    assert worst_q > lim - 0.01, "the adversarial actions should have reached the joint stops"


# ---------------------------------------------------------------- elasto-backlash


def test_backlash_loop_is_as_wide_as_the_backlash():
    p = ArmParams(gravity=0.0)
    sim = ArmSim(p, pulley_angles=np.zeros(3))
    u = np.zeros(3)
    sweep = np.concatenate([np.linspace(0, 1.5, 600), np.linspace(1.5, -1.5, 1200), np.linspace(-1.5, 1.5, 1200)])
    deflection = []
    for x in sweep:
        u[1] = x
        s = sim.step(u)
        deflection.append(s.pulley_angles[1] - s.link_angles[1])
    loop = np.array(deflection[600:])
    width = loop.max() - loop.min()
    assert abs(width - p.backlash) < 0.05 * p.backlash, f"loop width {width:.4f} rad, backlash {p.backlash:.4f}"
    # the loop's two sides: dragged on one edge going up, on the other coming down
    assert loop[:1200].min() < -0.45 * p.backlash and loop[1200:].max() > 0.45 * p.backlash


def test_zero_backlash_pulley_holds_its_link():
    p = ArmParams(backlash=0.0, gravity=0.0)
    sim = ArmSim(p, pulley_angles=np.zeros(3), joint_velocities=np.array([3.0, -2.0, 1.0]))
    for _ in range(400):
        s = sim.step(np.zeros(3))
    assert np.abs(s.link_angles).max() < 1e-6


def test_arm_held_by_its_pulleys_rests_where_statics_says():
    p = ArmParams()
    q = np.array([0.3, -0.2, 0.4])
    u = kinematics.holding_pulley_angles(q, p) + np.array([0.05, -0.05, 0.02])
    sim = ArmSim(p, joint_angles=q, pulley_angles=u)
    for _ in range(1000):
        s = sim.step(u)
    # each link hangs on the lower edge of its deadband, and the cables carry the static load
    np.testing.assert_allclose(s.link_angles, u - p.backlash / 2, atol=2e-4)
    assert np.abs(s.joint_velocities).max() < 1e-6
    expected = -kinematics.gravity_torques(s.joint_angles, p) / p.pulley_radius
    np.testing.assert_allclose(s.cable_tension, expected, rtol=1e-3)


def test_pulleys_respect_range_and_rate_limit():
    p = ArmParams()
    sim = ArmSim(p)
    prev = sim.state().pulley_angles
    for target in (np.full(3, 10.0), np.full(3, -10.0)):
        for _ in range(60):
            s = sim.step(target)
            assert np.all(np.abs(s.pulley_angles - prev) <= p.pulley_rate_limit + 1e-12)
            assert np.all(np.abs(s.pulley_angles) <= p.pulley_range + 1e-12)
            prev = s.pulley_angles


# ---------------------------------------------------------------- energy


def test_energy_never_rises_with_pulleys_held():
    """Nothing does work on the arm: step by step, through every cable and stop impact, the
    mechanical energy (kinetic, gravitational, the cables' elastic energy) never rises (to 1e-9 J),
    and it decays."""
    rng = np.random.default_rng(1)
    for gravity in (0.0, 9.81):
        for _ in range(2):
            p = ArmParams(gravity=gravity)
            q0 = rng.uniform(-0.5, 0.5, 3)
            # pulleys off-centre and fast links: the cables catch them hard
            u = kinematics.absolute_angles(q0) + rng.uniform(-0.5, 0.5, 3)
            sim = ArmSim(p, joint_angles=q0, pulley_angles=u, joint_velocities=rng.uniform(-5, 5, 3))
            e0 = e = sim.mechanical_energy()
            ke0 = sim.kinetic_energy()
            for _ in range(600):
                sim.step(u)
                new = sim.mechanical_energy()
                assert new <= e + 1e-9, f"energy rose from {e:.6e} J to {new:.6e} J"
                e = new
            assert sim.pulley_work == 0.0
            assert e0 - e > 0.95 * ke0 or sim.kinetic_energy() < 0.05 * ke0


def test_path_holding_angles_follows_the_path_and_marks_what_it_cannot_reach():
    """IK along a path, warm-started, then the holding angles; strict leaves NaN rows for a point
    out of reach and carries on from the last pose reached."""
    from cdra_gym.physics import path_holding_angles

    p = ArmParams()
    points = np.array([[1.4, 0.1], [1.35, 0.2], [3.0, 0.0], [1.3, 0.3]])
    q, u = path_holding_angles(points, p, strict=True)
    assert np.isnan(q[2]).all() and np.isnan(u[2]).all()
    reached = [0, 1, 3]
    np.testing.assert_allclose(kinematics.forward_kinematics(q[reached], p), points[reached], atol=1e-6)
    for i in reached:
        np.testing.assert_array_equal(u[i], kinematics.holding_pulley_angles(q[i], p))
    q_closest, _ = path_holding_angles(points, p)
    assert np.all(np.isfinite(q_closest)) and np.abs(q_closest[2]).max() <= p.joint_limit
