"""The elastic cables across their parameter space: the energy balance under any actions and payload,
a sweep of stiffness and damping (no NaN, chain whole, stops hard, a step response whose overshoot
changes smoothly), and the parameter sets the plant refuses."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import cdra_gym  # noqa: F401
from cdra_gym.physics import ArmParams, ArmSim, forward_kinematics
from cdra_gym.physics.params import MAX_PYMUNK_STEPS


def _actions(kind: str, steps: int, seed: int = 0) -> np.ndarray:
    k = np.arange(steps)[:, None]
    if kind == "bang":  # the bang-bang sequence: sign(sin(k / (7 + 13 i))) for joint i
        return np.sign(np.sin(k / (7 + 13 * np.arange(3))))
    if kind == "random":
        return np.random.default_rng(seed).uniform(-1, 1, (steps, 3))
    # into the stops and back: every joint driven to its limit, then to the other
    return np.where((k // 300) % 2 == 0, [1.0, -1.0, 1.0], [-1.0, 1.0, -1.0]) * np.ones((steps, 3))


def _damping(k: float, zeta: float, params: ArmParams | None = None) -> float:
    """The cable damping that gives ArmParams.cable_damping_ratio = zeta at stiffness k."""
    p = params or ArmParams()
    return 2.0 * zeta * math.sqrt(k * p.payload_link_moment)


# ---------------------------------------------------------------- energy


@pytest.mark.parametrize("payload", [0.0, 0.2, 1.0])
@pytest.mark.parametrize("gravity", [9.81, 0.0])
@pytest.mark.parametrize("kind", ["bang", "random", "stops"])
def test_energy_comes_only_from_the_pulleys(kind, gravity, payload):
    """Step by step, the mechanical energy never exceeds its start value plus the work the pulleys
    did through the cables (to 1e-6 J), and no joint spins up: the energy a payload could create
    before (366,407 rad/s with 1 kg under bang-bang actions) is not there."""
    env = gym.make("CDRA-Rhombus-v0", params={"gravity": gravity, "payload_mass": payload}).unwrapped
    env.reset(seed=0)
    sim = env.sim
    e0 = sim.mechanical_energy()
    worst, fastest = -math.inf, 0.0
    for a in _actions(kind, 1500):
        _, _, _, _, info = env.step(a)
        excess = sim.mechanical_energy() - e0 - sim.pulley_work
        worst = max(worst, excess)
        fastest = max(fastest, float(np.abs(info["joint_velocities"]).max()))
        assert excess <= 1e-6, f"energy exceeds start + pulley work by {excess:.3e} J at t={info['time']:.3f} s"
    # the pulleys move at most 39 rad/s; a link on a taut cable cannot go much faster
    assert fastest < 80.0, f"a joint reached {fastest:.1f} rad/s"


def test_soft_cable_energy_balance_with_payload():
    """The same balance on a soft, lightly damped cable (k = 50, damping ratio 0.1) with 0.5 kg."""
    p = ArmParams(payload_mass=0.5, cable_stiffness=50.0)
    p = p.replace(cable_damping=_damping(50.0, 0.1, p))
    env = gym.make("CDRA-Circle-v0", params=p).unwrapped
    env.reset(seed=0)
    sim = env.sim
    e0 = sim.mechanical_energy()
    for a in _actions("random", 1500, seed=3):
        env.step(a)
        assert sim.mechanical_energy() - e0 - sim.pulley_work <= 1e-6


# ---------------------------------------------------------------- sweep

SWEEP_K = (1.0, 1e2, 1e4, 1e6)
SWEEP_ZETA = (0.05, 0.3, 1.0, 5.0, 50.0)


def _step_overshoot(k: float, zeta: float, steps: int = 500) -> float:
    """Pulley C driven at the rate limit to 0.3 rad and held, no gravity, backlash or joint
    friction: link C's largest absolute angle over 0.3 rad, minus 1."""
    p = ArmParams(gravity=0.0, backlash=0.0, joint_damping=0.0, cable_stiffness=k, cable_damping=_damping(k, zeta))
    sim = ArmSim(p, pulley_angles=np.zeros(3))
    peak = 0.0
    target = np.array([0.3, 0.0, 0.0])
    for _ in range(steps):
        s = sim.step(target)
        peak = max(peak, float(s.link_angles[0]))
    return peak / 0.3 - 1.0


@pytest.mark.parametrize("k", SWEEP_K)
def test_step_response_overshoot_falls_smoothly_with_damping(k):
    over = [_step_overshoot(k, z) for z in SWEEP_ZETA]
    # a lightly damped cable rings past its pulley, a heavily damped one does not
    assert over[0] > 0.2, f"k={k}: overshoot {over[0]:.3f} at damping ratio 0.05"
    assert over[-1] < 0.02, f"k={k}: overshoot {over[-1]:.3f} at damping ratio 50"
    # monotone in the damping ratio: no jump of model along the sweep
    assert all(a >= b - 1e-3 for a, b in zip(over, over[1:], strict=False)), f"k={k}: {np.round(over, 4)}"


def test_step_response_is_continuous_in_stiffness():
    """Overshoot at a fixed damping ratio along a fine sweep of k: no jump where the number of
    pymunk steps changes or the cable turns from soft to stiff."""
    ks = np.logspace(2, 5, 13)
    over = np.array([_step_overshoot(k, 0.3, steps=300) for k in ks])
    steps = [ArmParams(cable_stiffness=k, cable_damping=_damping(k, 0.3)).pymunk_steps for k in ks]
    assert np.abs(np.diff(over)).max() < 0.05, f"overshoot {np.round(over, 4)} (pymunk steps {steps})"


@pytest.mark.parametrize("k", SWEEP_K)
@pytest.mark.parametrize("zeta", (0.05, 50.0))
def test_sweep_keeps_the_chain_whole_and_the_stops_hard(k, zeta):
    p = ArmParams(cable_stiffness=k, cable_damping=_damping(k, zeta))
    steps = 120 if p.pymunk_steps > 50 else 600
    env = gym.make("CDRA-Rhombus-v0", params=p).unwrapped
    env.reset(seed=0)
    actions = np.concatenate([_actions("bang", steps // 3), _actions("random", steps // 3), _actions("stops", steps // 3)])
    worst_q = 0.0
    for a in actions:
        _, _, _, _, info = env.step(a)
        assert np.all(np.isfinite(info["ee_pos"])) and np.all(np.isfinite(info["joint_velocities"]))
        fk = forward_kinematics(info["joint_angles"], p)
        assert np.linalg.norm(info["ee_pos"] - fk) < 1e-6
        ends = env.sim.pivot_positions()
        assert np.linalg.norm(ends[1:, 0] - ends[:-1, 1], axis=1).max() < 1e-6
        worst_q = max(worst_q, float(np.abs(info["joint_angles"]).max()))
    assert worst_q <= p.joint_limit + 1e-9, f"joint reached {worst_q:.6f} rad, limit {p.joint_limit:.6f}"


# ---------------------------------------------------------------- bad input


def test_backlash_the_pulleys_cannot_take_up_is_refused():
    with pytest.raises(ValueError, match="backlash.*pulley_range"):
        ArmParams(backlash=7.0)
    with pytest.raises(ValueError, match="backlash.*pulley_range"):
        gym.make("CDRA-Rhombus-v0", params={"backlash": 2.0, "pulley_range": 1.0})


def test_cable_the_numerics_cannot_hold_is_refused_at_construction():
    p = ArmParams(cable_stiffness=1e9, cable_damping=1.0)
    with pytest.raises(ValueError, match=f"cable_stiffness.*at most {MAX_PYMUNK_STEPS}"):
        ArmSim(p)
    with pytest.raises(ValueError, match="cable_stiffness"):
        gym.make("CDRA-Rhombus-v0", params=p)
    with pytest.raises(ValueError, match="cable_stiffness"):
        gym.make("CDRA-Rhombus-v0", randomize={"cable_stiffness": (1e5, 1e9), "cable_damping": (1.0, 1e3)})


def test_stiff_lightly_damped_cable_gets_enough_pymunk_steps():
    p = ArmParams(cable_stiffness=1e6, cable_damping=_damping(1e6, 0.05))
    assert p.pymunk_steps > 100
    assert ArmParams().pymunk_steps == ArmParams().substeps == 2
