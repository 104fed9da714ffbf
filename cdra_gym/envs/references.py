"""End-effector references: the paper's rhombus and circle, smooth random curves, and random
shapes of the paper's kind.

A reference is an (N, 2) float array of end-effector targets in m, one per control step, starting
at t = 0: a task of duration T at step dt has N = round(T / dt) + 1 points and lasts N - 1 steps.
"""

from __future__ import annotations

import numpy as np

from cdra_gym.physics import ArmParams, forward_kinematics, reach_residuals

RHOMBUS_VERTICES = np.array([[1.6, 0.0], [1.4, 0.4], [1.2, 0.0], [1.4, -0.4], [1.6, 0.0]])
"""Paper section 3.1: from rest at (1.6, 0) through (1.4, 0.4), (1.2, 0), (1.4, -0.4) and back."""
CIRCLE_CENTRE = np.array([1.45, 0.0])
CIRCLE_RADIUS = 0.15
"""Paper section 3.2: radius 0.15 about (1.45, 0), counter-clockwise from (1.6, 0)."""
MAX_AMPLITUDE = 2.0
"""Largest amplitude of a random reference (as a fraction of joint_limit; above 1 clipped)."""
PAPER_DURATION = 20.0
"""Both paper trajectories take 20 s (Figs. 10 and 13)."""
PAPER_LINK_LENGTH = 0.4
"""The paper arm's link length, m (Table 1), the unit of the random shapes' lengths."""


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


REACH_TOL = 1e-6
"""How far (m) a reference point may lie from the nearest reachable pose: the env refuses a
reference with a point farther (``CDRAEnv``), and ``random_shape`` draws again."""
SHAPE_KINDS = ("polygon", "ellipse")
SHAPE_BOX = ((1.1, 1.6), (-0.45, 0.45))
"""Where a random shape's vertices are drawn, m (x range, y range): about the paper's tasks' region
(for the paper's 0.4 m links; ``random_shape`` scales it, and its ellipses, with ``link_length``)."""


def random_shape(
    rng: np.random.Generator,
    params: ArmParams | None = None,
    duration: float = PAPER_DURATION,
    kind: str | None = None,
    tries: int = 100,
) -> np.ndarray:
    """A random shape of the paper's kind: from rest at the stretched arm's point (FK of q = 0, the
    paper's (1.6, 0)) once around a closed polygon of 3 to 5 vertices at constant speed (as the
    rhombus), or an ellipse through that point (as the circle), in ``duration`` s.

    The polygon's vertices are drawn uniformly in ``SHAPE_BOX`` and ordered by their angle about the
    box's centre, starting from the start's direction (a simple polygon); the ellipse has its centre on the line from the base through
    the start, semi-axes of 0.05-0.25 m along it and 0.05-0.4 m across, and a random sense. The
    lengths are the paper arm's (links of 0.4 m); an arm of other ``link_length`` draws them scaled
    by link_length / 0.4 (the same shapes in units of its links). A draw with a point outside the
    workspace (``REACH_TOL``, as the env checks) is drawn again (``tries`` times; then ValueError).
    Never the paper's own rhombus or circle (a draw of measure zero).
    """
    if kind is not None and kind not in SHAPE_KINDS:
        raise ValueError(f"kind must be one of {', '.join(SHAPE_KINDS)} or None, got {kind!r}")
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be finite and > 0, got {duration!r}")
    p = params or ArmParams()
    scale = p.link_length / PAPER_LINK_LENGTH
    box = tuple((lo * scale, hi * scale) for lo, hi in SHAPE_BOX)
    start = forward_kinematics(np.zeros(3), p).reshape(2)
    centre = np.array([np.mean(box[0]), np.mean(box[1])])
    angle0 = np.arctan2(start[1] - centre[1], start[0] - centre[0])
    for _ in range(tries):
        k = kind or SHAPE_KINDS[int(rng.integers(len(SHAPE_KINDS)))]
        if k == "polygon":
            n = int(rng.integers(3, 6))
            v = np.stack([rng.uniform(*box[0], n), rng.uniform(*box[1], n)], axis=1)
            # by angle about the box's centre from the start's direction: start, vertices, start is simple
            v = v[np.argsort(np.mod(np.arctan2(v[:, 1] - centre[1], v[:, 0] - centre[0]) - angle0, 2 * np.pi))]
            if rng.random() < 0.5:
                v = v[::-1]
            curve = polyline(np.vstack([start, v, start]), duration, p.control_dt)
        else:
            # across at most 0.9 sqrt(|start| a): the ellipse curves inward at the start faster than the reach circle
            a = rng.uniform(0.05, 0.25) * scale
            b = rng.uniform(0.05 * scale, min(0.4 * scale, 0.9 * np.sqrt(np.linalg.norm(start) * a)))
            axis = start / np.linalg.norm(start)
            theta = np.linspace(0.0, 2 * np.pi, n_points(duration, p.control_dt)) * rng.choice([-1.0, 1.0])
            along, across = a * (np.cos(theta) - 1.0), b * np.sin(theta)
            curve = start + along[:, None] * axis + across[:, None] * np.array([-axis[1], axis[0]])
        # a sparse check first (most rejected draws fail it), then every point
        if reach_residuals(curve[:: max(1, len(curve) // 50)], p).max() <= REACH_TOL and (
            reach_residuals(curve, p).max() <= REACH_TOL
        ):
            return curve
    raise ValueError(f"no random {kind or 'shape'} within the workspace in {tries} draws")


def validate_reference(reference: np.ndarray) -> np.ndarray:
    """A float64 copy of an (N, 2) finite reference with N >= 2; ValueError otherwise."""
    ref = np.asarray(reference, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2 or ref.shape[0] < 2:
        raise ValueError(f"reference must have shape (N, 2) with N >= 2, got {ref.shape}")
    if not np.all(np.isfinite(ref)):
        bad = int(np.argwhere(~np.isfinite(ref))[0, 0])
        raise ValueError(f"reference must be finite; row {bad} is {ref[bad].tolist()}")
    return ref.copy()
