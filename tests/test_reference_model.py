"""Sanity checks of the reference Lagrangian model itself (tests/reference_model.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from cdra_gym.physics.params import ArmParams
from tests.reference_model import HeldPulleys, PiecewiseLinearPulleys, ReferenceArm

SOFT = {"cable_stiffness": 20.0, "cable_damping": 0.5}


def _random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-1.5, 1.5, 3), rng.normal(size=3)


def _bodies(arm: ReferenceArm, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Link centres (3, 2) and tip (2,), written out from the chain geometry independently of points()."""
    L = arm.L
    pivot = np.array([L, 0.0])
    centres = []
    for a in phi:
        e = np.array([math.cos(a), math.sin(a)])
        centres.append(pivot + 0.5 * L * e)
        pivot = pivot + L * e
    return np.array(centres), pivot


@pytest.mark.parametrize("payload", [0.0, 0.3])
def test_mass_matrix_matches_bodywise_kinetic_energy(payload: float) -> None:
    p = ArmParams(payload_mass=payload)
    arm = ReferenceArm(p)
    rng = np.random.default_rng(0)
    for _ in range(20):
        phi, v = _random_state(rng)
        M = arm.mass_matrix(phi)
        assert np.allclose(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        h = 1e-6
        (c1, t1), (c0, t0) = _bodies(arm, phi + h * v), _bodies(arm, phi - h * v)
        vc, vt = (c1 - c0) / (2 * h), (t1 - t0) / (2 * h)
        brute = 0.5 * p.link_mass * np.sum(vc**2) + 0.5 * p.link_moment * np.sum(v**2) + 0.5 * payload * vt @ vt
        assert 0.5 * v @ M @ v == pytest.approx(brute, rel=1e-8)
        assert np.allclose(arm.points(phi)[0], _bodies(arm, phi)[0])
        assert np.allclose(arm.ee_pos(phi), _bodies(arm, phi)[1])


def test_mass_matrix_textbook_entries() -> None:
    p = ArmParams(payload_mass=0.2)
    M = ReferenceArm(p).mass_matrix(np.zeros(3))
    m, L, w, mp = p.link_mass, p.link_length, p.link_width, p.payload_mass
    # link A alone about its pivot: bar about its end plus the tip mass
    assert M[2, 2] == pytest.approx(m * L**2 / 3 + m * w**2 / 12 + mp * L**2)
    # a straight rigid arm about the pivot of C: sum of the entries
    rigid = sum(m * (L**2 + w**2) / 12 + m * ((i + 0.5) * L) ** 2 for i in range(3)) + mp * (3 * L) ** 2
    assert M.sum() == pytest.approx(rigid)


def test_fast_rhs_and_jacobian_match_reference_equations() -> None:
    rng = np.random.default_rng(1)
    for params in (ArmParams(**SOFT, backlash=0.2, payload_mass=0.05), ArmParams(backlash=0.0)):
        arm = ReferenceArm(params)
        for _ in range(50):
            phi, v = _random_state(rng)
            z = np.concatenate([phi, 0.3 * v, [0.0]])
            u0, r = rng.normal(size=3) * 0.3, rng.normal(size=3)
            u = u0 + r * 0.002
            f = arm.segment_rhs(0.0, u0.tolist(), r.tolist())
            assert np.allclose(f(0.002, z), arm._rhs_u(z, u, r), rtol=1e-12, atol=1e-12)
            assert np.allclose(arm.rhs(0.0, z, HeldPulleys(u)), arm._rhs_u(z, u, np.zeros(3)))
        # Jacobian against central differences, at a state off the cable kinks
        z = np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.05, 0.0])
        u, r = np.array([0.5, -0.5, 0.1]), np.array([0.3, 0.1, -0.2])
        num = np.empty((7, 7))
        for j in range(7):
            dz = np.zeros(7)
            dz[j] = 1e-7
            num[:, j] = (arm._rhs_u(z + dz, u, r) - arm._rhs_u(z - dz, u, r)) / 2e-7
        J = arm._jac_u(z, u, r)
        assert np.allclose(J, num, rtol=1e-5, atol=1e-5 * np.abs(J).max())


def test_cable_law() -> None:
    p = ArmParams(cable_stiffness=100.0, cable_damping=2.0, backlash=0.4)
    arm = ReferenceArm(p)
    z3 = np.zeros(3)
    assert np.all(arm.cable_torques(np.full(3, 0.19), z3, z3, z3) == 0)  # inside the deadband
    assert arm.cable_torques(np.full(3, 0.3), z3, z3, z3)[0] == pytest.approx(-10.0)  # spring, pulls back
    assert arm.cable_torques(np.full(3, -0.3), z3, z3, z3)[0] == pytest.approx(10.0)
    assert arm.cable_torques(np.full(3, 0.3), np.full(3, -10.0), z3, z3)[0] == 0.0  # never pushes
    assert arm.cable_torques(np.full(3, 0.3), np.full(3, 1e3), z3, z3)[0] == pytest.approx(-p.cable_max_torque)
    assert arm.cable_torques(np.full(3, 5e3), z3, z3, z3)[0] == pytest.approx(-p.cable_max_torque)  # cap


def test_piecewise_linear_pulleys() -> None:
    t = np.array([0.0, 0.1, 0.3])
    a = np.array([[0.0, 0.0, 0.0], [0.1, -0.2, 0.0], [0.1, 0.0, 0.4]])
    pul = PiecewiseLinearPulleys(t, a)
    assert np.allclose(pul.angles(0.05), [0.05, -0.1, 0.0])
    assert np.allclose(pul.angles(0.1), a[1])
    assert np.allclose(pul.rates(0.1), [0.0, 1.0, 2.0])  # right-continuous
    assert np.allclose(pul.rates(0.0999), [1.0, -2.0, 0.0])
    assert np.allclose(pul.angles(1.0), a[2]) and np.all(pul.rates(1.0) == 0)


def _relative_drift(run: dict) -> float:
    e = run["energy"]
    scale = max(abs(e[0]), np.ptp(e), 0.5 * run["phidot"].max() ** 2 * 1e-3)
    return float(np.abs(e - e[0]).max() / scale)


@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_energy_conserved_without_dissipation(gravity: float) -> None:
    p = ArmParams(cable_stiffness=20.0, backlash=0.3, joint_damping=0.0, gravity=gravity)
    arm = ReferenceArm(p, cable_damping=0.0)
    u = np.array([-0.2, -0.3, -0.3])
    phi0 = np.array([-0.3, -0.4, -0.35])
    v0 = np.array([1.0, -1.5, 2.0]) if gravity == 0 else np.array([0.5, -0.5, 0.5])
    t = np.linspace(0.0, 3.0, 601)
    # rtol 1e-10: at the default 1e-9 the drift is the integrator's error at the contact kinks, which
    # moves with the machine's rounding (1.8e-8 on one CPU, 2.4e-6 on another, at gravity 0); at 1e-10
    # it is 1.1e-7 there and falls 10x per decade of rtol, as an integration error does
    run = arm.simulate(t, HeldPulleys(u), phi0, v0, rtol=1e-10, atol=1e-12)
    assert np.any(np.abs(run["phi"] - u) > p.backlash / 2)  # the cables were engaged
    assert np.all(run["work"] == 0)
    assert _relative_drift(run) < 1e-6


def test_energy_conserved_stiff_cable() -> None:
    p = ArmParams(joint_damping=0.0)
    arm = ReferenceArm(p, cable_damping=0.0)
    t = np.linspace(0.0, 0.3, 61)
    run = arm.simulate(t, HeldPulleys(np.zeros(3)), np.array([-0.5, -0.6, -0.4]), np.array([0.5, -1.0, 1.0]))
    assert np.any(np.abs(run["phi"]) > p.backlash / 2)
    assert _relative_drift(run) < 1e-6


def _moving_pulleys(duration: float, dt: float = 0.005) -> PiecewiseLinearPulleys:
    t = np.arange(0.0, duration + dt / 2, dt)
    return PiecewiseLinearPulleys(t, 0.3 * np.sin(2 * np.pi * 0.8 * t[:, None] + np.array([0.0, 1.0, 2.0])))


@pytest.mark.parametrize("params", [ArmParams(**SOFT), ArmParams(payload_mass=0.1)], ids=["soft", "stiff"])
def test_energy_bounded_by_pulley_work(params: ArmParams) -> None:
    arm = ReferenceArm(params)
    duration = 2.0 if params.cable_stiffness < 1e3 else 0.3
    pul = _moving_pulleys(duration)
    run = arm.simulate(pul.times, pul, np.array([-0.4, -0.5, -0.5]), np.zeros(3))
    assert np.abs(run["work"]).max() > 1e-3
    assert np.all(run["energy"] <= run["energy"][0] + run["work"] + 1e-9)


def test_interval_scheme_matches_plain_integration() -> None:
    """Interval-by-interval integration (breakpoints known) equals one solve_ivp over the plain pulley functions."""

    class Plain:
        def __init__(self, pul: PiecewiseLinearPulleys) -> None:
            self.angles, self.rates = pul.angles, pul.rates

    arm = ReferenceArm(ArmParams(**SOFT))
    pul = _moving_pulleys(0.5)
    t = np.linspace(0.0, 0.5, 37)  # off the breakpoints
    a = arm.simulate(t, pul, np.array([-0.4, -0.5, -0.5]), np.zeros(3))
    b = arm.simulate(t, Plain(pul), np.array([-0.4, -0.5, -0.5]), np.zeros(3), max_step=1e-3)
    assert np.abs(a["phi"] - b["phi"]).max() < 1e-6
    assert np.abs(a["work"] - b["work"]).max() < 1e-7


def test_small_oscillation_matches_linearisation() -> None:
    p = ArmParams(cable_stiffness=5.0, cable_damping=0.05)
    arm = ReferenceArm(p)
    u = np.zeros(3)
    phi_eq = arm.equilibrium(u, np.full(3, -0.6))
    assert np.all(-phi_eq - p.backlash / 2 > 0.02)  # every cable engaged, hanging side
    A = arm.linearise(phi_eq, u)
    num = np.empty((6, 6))
    z_eq = np.concatenate([phi_eq, np.zeros(3)])
    for j in range(6):
        dz = np.zeros(6)
        dz[j] = 1e-7
        num[:, j] = (arm.rhs(0, z_eq + dz, HeldPulleys(u)) - arm.rhs(0, z_eq - dz, HeldPulleys(u))) / 2e-7
    assert np.allclose(A, num, rtol=1e-5, atol=1e-6 * np.abs(A).max())

    lam, vec = np.linalg.eig(A)
    slow = np.argmin(np.abs(lam.imag) + 1e6 * (lam.imag <= 0))  # the slowest oscillatory mode
    x0 = 1e-3 * np.real(vec[:, slow]) / np.abs(vec[:3, slow]).max()
    period = 2 * np.pi / lam[slow].imag
    t = np.linspace(0.0, 4 * period, 2001)
    run = arm.simulate(t, HeldPulleys(u), phi_eq + x0[:3], x0[3:])
    dev = np.hstack([run["phi"] - phi_eq, run["phidot"]])
    coef = np.linalg.solve(vec, x0)
    lin = np.real((vec * coef) @ np.exp(np.outer(lam, t))).T  # expm(A t) x0 by modes
    assert np.allclose(lin[10], expm(A * t[10]) @ x0)
    assert np.abs(dev - lin).max() < 0.01 * np.abs(x0).max()
    j = int(np.argmax(np.abs(x0[:3])))
    crossings = t[:-1][np.diff(np.sign(dev[:, j])) != 0]
    measured = np.pi * (len(crossings) - 1) / (crossings[-1] - crossings[0])
    assert measured == pytest.approx(lam[slow].imag, rel=0.01)
