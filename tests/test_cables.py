"""The elastic cables across their parameter space: the energy balance under any actions and payload,
a sweep of stiffness and damping (no NaN, chain whole, stops hard, a step response whose overshoot
changes smoothly), and the parameter sets the plant refuses."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from reference_model import PiecewiseLinearPulleys, ReferenceArm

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
    # the pulleys move at most 39 rad/s, so adjacent links driven apart reach about 80 rad/s, more
    # for a moment where the chain whips; the energy the plant used to create spun them to 1e3-1e5
    assert fastest < 200.0, f"a joint reached {fastest:.1f} rad/s"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["bang", "random", "stops"])
@pytest.mark.parametrize("world", ["", "-Horizontal", "-SoftCable", "-Randomized"])
def test_energy_comes_only_from_the_pulleys_over_whole_episodes_in_every_world(world, kind):
    """The balance above over the whole 20 s rhombus (4000 steps) in each world, on three draws of
    the randomised one."""
    env = gym.make(f"CDRA-Rhombus{world}-v0").unwrapped
    for seed in range(3 if world == "-Randomized" else 1):
        env.reset(seed=seed)
        sim = env.sim
        e0 = sim.mechanical_energy()
        for a in _actions(kind, 4000, seed=seed):
            _, _, _, _, info = env.step(a)
            excess = sim.mechanical_energy() - e0 - sim.pulley_work
            assert excess <= 1e-6, f"{env.params}: {excess:.3e} J above start + pulley work at t={info['time']:.3f} s"
        assert info["time"] == pytest.approx(20.0)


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
SWEEP_ZETA = tuple(np.logspace(np.log10(0.05), np.log10(50.0), 13))
STEP_STEPS = 400


def _step_params(k: float, zeta: float) -> ArmParams:
    """No gravity, backlash or joint friction, and a slip tension no stretch can reach (1e7 N m,
    10 rad at k = 1e6 N m/rad, past ``ArmParams.max_cable_stretch``): the cables are linear
    spring-dampers."""
    return ArmParams(
        gravity=0.0,
        backlash=0.0,
        joint_damping=0.0,
        cable_max_tension=1e8,
        cable_stiffness=k,
        cable_damping=_damping(k, zeta),
    )


def _step_overshoot(k: float, zeta: float, steps: int = STEP_STEPS) -> tuple[float, np.ndarray]:
    """Pulley C driven at the rate limit to 0.3 rad and held: link C's largest absolute angle over
    0.3 rad, minus 1, and the pulley angles (for the reference model)."""
    sim = ArmSim(_step_params(k, zeta), pulley_angles=np.zeros(3))
    peak = 0.0
    target = np.array([0.3, 0.0, 0.0])
    pulleys = [np.zeros(3)]
    for _ in range(steps):
        s = sim.step(target)
        peak = max(peak, float(s.link_angles[0]))
        pulleys.append(s.pulley_angles)
    return peak / 0.3 - 1.0, np.array(pulleys)


def _reference_overshoot(k: float, zeta: float, pulleys: np.ndarray) -> float:
    p = _step_params(k, zeta)
    t = np.arange(len(pulleys)) * p.control_dt
    run = ReferenceArm(p).simulate(t, PiecewiseLinearPulleys(t, pulleys), np.zeros(3), np.zeros(3))
    return float(run["phi"][:, 0].max()) / 0.3 - 1.0


@pytest.mark.parametrize("k", SWEEP_K)
def test_step_response_overshoot_changes_smoothly_with_damping(k):
    """Along 13 damping ratios from 0.05 to 50 the overshoot moves by less than 0.15 from one to the
    next (no jump of model), the lightly damped cable rings past its pulley more than the heavily
    damped one, and where the reference model is quick to run (k <= 100) the plant's overshoot is
    the reference's within 0.03. The overshoot is not monotone in the damping: through the chain, a
    heavily damped cable on link C drags links B and A along, and they carry link C past its pulley
    (the reference model shows the same)."""
    # a stiff cable's response is over within a few ringing periods: 0.1 s is plenty
    runs = [_step_overshoot(k, z, steps=STEP_STEPS if k < 1e5 else 20) for z in SWEEP_ZETA]
    over = np.array([o for o, _ in runs])
    assert np.abs(np.diff(over)).max() < 0.15, f"k={k}: overshoot {np.round(over, 3)}"
    assert over[0] > over[6], f"k={k}: overshoot {np.round(over, 3)}"
    if k <= 100:
        for n in (0, 4, 8, 12):
            ref = _reference_overshoot(k, SWEEP_ZETA[n], runs[n][1])
            assert abs(over[n] - ref) < 0.03, f"k={k}, zeta={SWEEP_ZETA[n]:.3f}: {over[n]:.4f} vs reference {ref:.4f}"


def test_step_response_is_continuous_in_stiffness():
    """Overshoot at damping ratio 0.3 along a fine sweep of k from 1e2 to 1e5, where the number of
    pymunk steps goes from 2 to 39 and the ringing period from slower to faster than the pulley's
    move: within 0.02 of the reference model's at every point (the first-order integrator's error
    at 2 pymunk steps is 0.013), so no jump where the step count
    changes."""
    for k in np.logspace(2, 5, 13):
        over, pulleys = _step_overshoot(k, 0.3, steps=300)
        ref = _reference_overshoot(k, 0.3, pulleys)
        steps = _step_params(k, 0.3).pymunk_steps
        assert abs(over - ref) < 0.02, f"k={k:.0f} ({steps} pymunk steps): overshoot {over:.4f}, reference {ref:.4f}"


@pytest.mark.parametrize("k", SWEEP_K)
@pytest.mark.parametrize("zeta", (0.05, 50.0))
def test_sweep_keeps_the_chain_whole_and_the_stops_hard(k, zeta):
    p = ArmParams(cable_stiffness=k, cable_damping=_damping(k, zeta))
    steps = 120 if p.pymunk_steps > 50 else 600
    env = gym.make("CDRA-Rhombus-v0", params=p).unwrapped
    env.reset(seed=0)
    actions = np.concatenate(
        [_actions("bang", steps // 3), _actions("random", steps // 3), _actions("stops", steps // 3)]
    )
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


def test_a_long_cable_solve_is_not_cut_short():
    """A state a TD3 training reached at the paper's defaults (tests/data/long_cable_solve.npz: the
    arm, then 22 control steps of pulley targets): cables 1 and 2 slipping, joint 2 on its stop,
    joint 1 nearing its own. One pymunk step's cable solve needs 13 Newton iterations there; cut at
    12 it applied a stop torque of 1.7e3 N m, the joints spun up to 700 rad/s and the state went
    non-finite two control steps later. The energy balance holds through it, and the limits."""
    data = np.load(Path(__file__).parent / "data" / "long_cable_solve.npz")
    p = ArmParams()
    sim = ArmSim(p, data["joint_angles"], data["pulley_angles"], data["joint_velocities"])
    e0 = sim.mechanical_energy()
    for k, target in enumerate(data["pulley_targets"]):
        s = sim.step(target)
        excess = sim.mechanical_energy() - e0 - sim.pulley_work
        assert excess <= 1e-6, f"step {k}: {excess:.3e} J above start + pulley work"
        assert np.all(np.abs(s.joint_angles) <= p.joint_limit + 1e-9), f"step {k}: {s.joint_angles}"
        assert np.abs(s.joint_velocities).max() < 10.0, f"step {k}: joints at {s.joint_velocities} rad/s"
    assert np.abs(s.joint_angles[0] + p.joint_limit) < 1e-6  # joint 1 came onto its stop, and stays there
