"""The plant against an independent model: tests/reference_model.py, a reduced-coordinate Lagrangian of
the chain written from the physics (not from ArmSim) and integrated by scipy at tight tolerances.

Soft underdamped, critically damped and the paper's stiff cables; with and without gravity, backlash
and a payload: excitations of several seconds that move the end effector by at least 0.1 m without
touching the joint stops. Target: end-effector RMS <= 1 mm and max <= 5 mm. And the slowest mode of
the arm ringing on a soft cable: frequency and decay rate within 5% of the linearised model.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from reference_model import PiecewiseLinearPulleys, ReferenceArm
from scipy.optimize import curve_fit

from cdra_gym.envs.presets import WORLDS
from cdra_gym.physics import ArmParams, ArmSim, absolute_angles, forward_kinematics, holding_pulley_angles

DURATION = 4.0  # s


def _damping(k: float, zeta: float, **fields: float) -> float:
    return 2.0 * zeta * math.sqrt(k * ArmParams(**fields).payload_link_moment)


def _case(k: float, zeta: float | None, **fields: float) -> ArmParams:
    c = 1e3 if zeta is None else _damping(k, zeta, **fields)
    return ArmParams(cable_stiffness=k, cable_damping=c, **fields)


CASES = {
    # soft, underdamped: the links ring
    "soft-gravity-backlash": _case(5.0, 0.1),
    "soft-horizontal-payload": _case(5.0, 0.1, gravity=0.0, backlash=0.0, payload_mass=0.3),
    "soft50-gravity-backlash-payload": _case(50.0, 0.3, payload_mass=0.2),
    # critically damped
    "critical-gravity-payload": _case(50.0, 1.0, backlash=0.0, payload_mass=0.5),
    # The links float across the deadband for most of this run: with nothing to hold them, every
    # error of the first-order integrator stays, and at the default 2 pymunk steps the end effector
    # misses the target; 8 steps meet it.
    "critical-horizontal-backlash": _case(50.0, 1.0, gravity=0.0, backlash=0.3, substeps=8),
    # the paper's stiff, heavily overdamped cable
    "paper": _case(1e5, None),
    "paper-horizontal-backlash-payload": _case(1e5, None, gravity=0.0, backlash=0.3, payload_mass=0.2),
    "paper-no-backlash-payload": _case(1e5, None, backlash=0.0, payload_mass=1.0),
}


def _excitation(p: ArmParams, steps: int, q0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Start pose and pulley targets: the pulleys swing with different periods, by 0.15 rad where
    gravity keeps the links on their cables and by that much beyond the deadband's half width where
    it does not (in the horizontal world the links float across the deadband at each reversal, so a
    narrower backlash, 0.3 rad, keeps them clear of the joint stops)."""
    q0 = np.array([0.0, -0.1, 0.1]) if q0 is None else q0
    u0 = holding_pulley_angles(q0, p)
    t = np.arange(1, steps + 1) * p.control_dt
    swing = 0.15 if p.gravity > 0 else p.backlash / 2 + 0.1
    ramp = np.minimum(t / 0.5, 1.0)[:, None]
    periods = np.array([1.7, 2.3, 2.9]) * (1.0 if p.gravity > 0 else 3.0)
    wave = np.sin(2 * np.pi * t[:, None] / periods + np.array([0.0, 0.6, 1.3]))
    # the same absolute swing on every link keeps the relative joint angles small; where gravity
    # does not keep the links on their cables, the pulleys move as one (the arm swings as a body)
    own = 0.2 if p.gravity > 0 else 0.0
    targets = u0 + ramp * swing * ((1 - own) * wave[:, :1] + own * wave)
    return q0, targets


def _run_both(p: ArmParams, q0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    steps = int(round(DURATION / p.control_dt))
    q0, targets = _excitation(p, steps, q0)
    sim = ArmSim(p, joint_angles=q0)
    start = sim.state()
    ee, pulleys = [start.ee_pos], [start.pulley_angles]
    for u in targets:
        s = sim.step(u)
        ee.append(s.ee_pos)
        pulleys.append(s.pulley_angles)
        assert np.abs(s.joint_angles).max() < p.joint_limit - 0.02, f"the excitation touched a stop: {s}"
    times = np.arange(steps + 1) * p.control_dt
    ref = ReferenceArm(p).simulate(
        times, PiecewiseLinearPulleys(times, np.array(pulleys)), absolute_angles(q0), np.zeros(3)
    )
    return np.array(ee), ref["ee"], ref


def _box_corners(world: str) -> dict[str, ArmParams]:
    """ArmParams at every corner of a world's randomised box, by a readable name."""
    box = WORLDS[world].randomize
    corners = {}
    for values in itertools.product(*[(r[0], r[1]) for r in box.values()]):
        fields = dict(zip(box, values, strict=True))
        corners[",".join(f"{k}={v:g}" for k, v in fields.items())] = ArmParams(**fields)
    return corners


RANDOMISED_CORNERS = _box_corners("Randomized")


@pytest.mark.parametrize("name", list(CASES))
def test_plant_matches_the_reference_model(name):
    _check_against_reference(name, CASES[name])


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RANDOMISED_CORNERS))
def test_plant_matches_the_reference_model_at_the_randomised_worlds_corners(name):
    """The same target at the 16 corners of CDRA-*-Randomized-v0's box (payload, cable stiffness
    and damping, backlash), where the cables run from damping ratio 0.05 to 216 (measured: at most
    0.16 mm RMS and 1.5 mm max)."""
    _check_against_reference(name, RANDOMISED_CORNERS[name])


# Inclined, loaded starts: link A (and the others) far from level, where a payload's offset centre
# of gravity once put link A 74 mm off its joint at reset (every case above starts with link A level).
INCLINED = {
    "paper-payload-inclined": (ArmParams(payload_mass=0.3), [0.5, -0.2, 0.4]),
    "paper-payload-down": (ArmParams(payload_mass=0.5, backlash=0.3), [-0.6, 0.3, -0.5]),
    "soft50-payload-inclined": (_case(50.0, 0.3, payload_mass=0.2), [0.3, 0.4, -0.6]),
    "critical-horizontal-payload-inclined": (
        _case(50.0, 1.0, gravity=0.0, backlash=0.0, payload_mass=0.3),
        [0.7, -0.5, 0.3],
    ),
    "paper-randomized-corner-inclined": (
        ArmParams(payload_mass=0.5, cable_stiffness=1e3, cable_damping=10.0, backlash=math.pi / 2),
        [0.4, 0.2, 0.3],
    ),
}


# two in the default tier, all in the slow one (the reference model takes ~15 s a case)
_INCLINED_DEFAULT = ("paper-payload-inclined", "soft50-payload-inclined")


@pytest.mark.parametrize(
    "name", [n if n in _INCLINED_DEFAULT else pytest.param(n, marks=pytest.mark.slow) for n in INCLINED]
)
def test_plant_matches_the_reference_model_from_inclined_loaded_starts(name):
    p, q0 = INCLINED[name]
    sim = ArmSim(p, joint_angles=q0)
    ends = sim.pivot_positions()
    assert np.abs(ends[1:, 0] - ends[:-1, 1]).max() < 1e-12, f"{name}: the chain starts torn"
    assert np.allclose(sim.state().ee_pos, forward_kinematics(np.array(q0), p), atol=1e-12, rtol=0)
    _check_against_reference(name, p, np.array(q0))


def _check_against_reference(name: str, p: ArmParams, q0: np.ndarray | None = None) -> None:
    ee, ref_ee, _ = _run_both(p, q0)
    travel = np.linalg.norm(ee - ee[0], axis=1).max()
    assert travel >= 0.1, f"the excitation moved the end effector by only {travel * 1e3:.0f} mm"
    err = np.linalg.norm(ee - ref_ee, axis=1)
    rms, worst = math.sqrt(float(np.mean(err**2))), float(err.max())
    assert rms <= 1e-3 and worst <= 5e-3, (
        f"{name}: end effector {rms * 1e3:.3f} mm RMS, {worst * 1e3:.3f} mm max from the reference "
        f"(travel {travel * 1e3:.0f} mm, {p.pymunk_steps} pymunk steps per control step)"
    )


def test_soft_cable_rings_at_the_linearised_frequency_and_decay():
    """The slowest mode of the arm hanging on soft cables (k = 5 N m/rad, damping ratio 0.1 on link
    A), excited alone from the linearised model's eigenvector with the pulleys held: the plant's
    frequency and decay rate, fitted to link C's angle, within 5% of the eigenvalue's."""
    p = _case(5.0, 0.1)
    ref = ReferenceArm(p)
    q_hold = np.zeros(3)
    u = holding_pulley_angles(q_hold, p)
    phi_eq = ref.equilibrium(u, absolute_angles(q_hold))
    a = ref.linearise(phi_eq, u)
    vals, vecs = np.linalg.eig(a)
    ringing = np.flatnonzero(vals.imag > 1e-6)
    mode = ringing[np.argmin(np.abs(vals[ringing].imag))]
    lam, vec = vals[mode], vecs[:, mode]
    vec = vec * np.exp(-1j * np.angle(vec[np.argmax(np.abs(vec[:3]))]))  # angles in phase: start at rest-ish
    z0 = np.real(vec)
    z0 = 0.01 * z0 / np.abs(z0[:3]).max()  # 0.01 rad: the cables stay engaged (static deflection >= 0.04)
    phi0, phidot0 = phi_eq + z0[:3], z0[3:]
    q0 = np.diff(np.concatenate([[0.0], phi0]))
    qd0 = np.diff(np.concatenate([[0.0], phidot0]))
    sim = ArmSim(p, joint_angles=q0, pulley_angles=u, joint_velocities=qd0)
    steps = 800
    x = np.empty(steps)
    for n in range(steps):
        x[n] = sim.step(u).link_angles[0] - phi_eq[0]
    t = np.arange(1, steps + 1) * p.control_dt

    def model(t, amp, sigma, omega, phase):
        return amp * np.exp(sigma * t) * np.cos(omega * t + phase)

    guess = (np.abs(x).max(), lam.real, lam.imag, 0.0)
    (amp, sigma, omega, phase), _ = curve_fit(model, t, x, p0=guess, maxfev=20000)
    assert abs(omega / lam.imag - 1) < 0.05, f"frequency {omega:.4f} rad/s, linearised {lam.imag:.4f}"
    assert abs(sigma / lam.real - 1) < 0.05, f"decay rate {sigma:.4f} 1/s, linearised {lam.real:.4f}"


@pytest.mark.parametrize(
    "k, zeta, fields",
    [
        (5.0, 0.1, {}),
        (50.0, 0.1, {"payload_mass": 0.5}),
        (50.0, 0.1, {"gravity": 4.905}),
        (1e3, 1.0, {}),
        (50.0, None, {"cable_damping": 50.0}),  # overdamped: the slow root
        (1e5, None, {}),  # the paper's cable
    ],
)
def test_slow_cable_rate_is_the_slowest_mode_of_the_linearised_model(k, zeta, fields):
    """ArmParams.slow_cable_rate (mass-matrix eigenvalues over the joint range, gravity left out)
    against the slowest eigenvalue of the reference model linearised about the hanging home pose."""
    fields = dict(fields)
    if zeta is not None:
        fields["cable_damping"] = _damping(k, zeta, **fields)
    p = ArmParams(cable_stiffness=k, **fields)
    ref = ReferenceArm(p)
    u = holding_pulley_angles(np.zeros(3), p)
    vals = np.linalg.eigvals(ref.linearise(ref.equilibrium(u, np.zeros(3)), u))
    assert p.slow_cable_rate == pytest.approx(float(np.min(-vals.real)), rel=0.06)
