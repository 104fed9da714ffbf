"""End-effector references: the paper's rhombus and circle, and smooth random curves.

A reference is an (N, 2) float array of end-effector targets in m, one per control step, starting
at t = 0: a task of duration T at step dt has N = round(T / dt) + 1 points and lasts N - 1 steps.
"""

from __future__ import annotations

import numpy as np

from cdra_gym.physics import ArmParams, forward_kinematics

RHOMBUS_VERTICES = np.array([[1.6, 0.0], [1.4, 0.4], [1.2, 0.0], [1.4, -0.4], [1.6, 0.0]])
"""Paper section 3.1: from rest at (1.6, 0) through (1.4, 0.4), (1.2, 0), (1.4, -0.4) and back."""
CIRCLE_CENTRE = np.array([1.45, 0.0])
CIRCLE_RADIUS = 0.15
"""Paper section 3.2: radius 0.15 about (1.45, 0), counter-clockwise from (1.6, 0)."""
MAX_AMPLITUDE = 2.0
"""Largest amplitude of a random reference (as a fraction of joint_limit; above 1 clipped)."""
PAPER_DURATION = 20.0
"""Both paper trajectories take 20 s (Figs. 10 and 13)."""


def n_points(duration: float, dt: float) -> int:
    return int(round(duration / dt)) + 1


def polyline(vertices: np.ndarray, duration: float, dt: float) -> np.ndarray:
    """Constant speed along a closed or open polyline, from its first vertex to its last."""
    vertices = np.asarray(vertices, dtype=float)
    seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, cum[-1], n_points(duration, dt))
    return np.stack([np.interp(s, cum, vertices[:, 0]), np.interp(s, cum, vertices[:, 1])], axis=1)


def rhombus(dt: float = 0.005, duration: float = PAPER_DURATION) -> np.ndarray:
    """The paper's rhombus (section 3.1), constant speed along each side."""
    return polyline(RHOMBUS_VERTICES, duration, dt)


def circle(dt: float = 0.005, duration: float = PAPER_DURATION) -> np.ndarray:
    """The paper's circle (section 3.2): one counter-clockwise turn from (1.6, 0)."""
    theta = np.linspace(0.0, 2 * np.pi, n_points(duration, dt))
    return CIRCLE_CENTRE + CIRCLE_RADIUS * np.stack([np.cos(theta), np.sin(theta)], axis=1)


def random_reference(
    rng: np.random.Generator,
    params: ArmParams | None = None,
    duration: float = 10.0,
    harmonics: int = 3,
    max_frequency: float = 0.15,
    amplitude: float = 0.6,
    return_joint_angles: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """A smooth random end-effector curve that the arm can follow.

    Drawn in joint space (so every point is reachable within the joint limits): each joint is an
    offset plus a few sinusoids of random frequency up to max_frequency (Hz) and random phase,
    with |q| <= amplitude * joint_limit, then mapped through the forward kinematics. An amplitude
    above 1 is clipped at the joint limits: the joints dwell on their stops (amplitude 1.2: about a
    fifth of the time with some joint at its stop), so the curve follows the workspace boundary
    for a while, as the paper's tasks do. With ``return_joint_angles``, returns (curve, joint
    angles), the joint angles of shape (N, 3).
    """
    if not np.isfinite(amplitude) or not 0 < amplitude <= MAX_AMPLITUDE:
        raise ValueError(f"amplitude must be in (0, {MAX_AMPLITUDE:g}], got {amplitude!r}")
    p = params or ArmParams()
    t = np.arange(n_points(duration, p.control_dt)) * p.control_dt
    bound = amplitude * p.joint_limit
    q = np.empty((t.size, 3))
    for j in range(3):
        centre = rng.uniform(-0.4, 0.4) * bound
        weights = rng.dirichlet(np.ones(harmonics)) * (bound - abs(centre))
        freq = rng.uniform(0.2, 1.0, harmonics) * max_frequency
        phase = rng.uniform(0, 2 * np.pi, harmonics)
        q[:, j] = centre + (weights * np.sin(2 * np.pi * freq * t[:, None] + phase)).sum(axis=1)
    q = np.clip(q, -p.joint_limit, p.joint_limit)  # amplitude <= 1: rounding only
    curve = forward_kinematics(q, p)
    return (curve, q) if return_joint_angles else curve


def validate_reference(reference: np.ndarray) -> np.ndarray:
    """A float64 copy of an (N, 2) finite reference with N >= 2; ValueError otherwise."""
    ref = np.asarray(reference, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2 or ref.shape[0] < 2:
        raise ValueError(f"reference must have shape (N, 2) with N >= 2, got {ref.shape}")
    if not np.all(np.isfinite(ref)):
        bad = int(np.argwhere(~np.isfinite(ref))[0, 0])
        raise ValueError(f"reference must be finite; row {bad} is {ref[bad].tolist()}")
    return ref.copy()
