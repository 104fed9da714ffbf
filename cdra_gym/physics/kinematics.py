"""Kinematics of the planar arm and the cable coupling (no simulator needed).

Joint angles q = (q_C, q_B, q_A) are relative: q_C is link C against the base link D, q_B is
link B against link C, q_A is link A against link B. The absolute angle of link i is the sum of
the joint angles up to it, phi = COUPLING @ q. The chain's equations (the end effector and
its Jacobian, the mass matrix, gravity) live in ``cdra_gym.physics.chain``. With pulley and idler radii equal, cable i takes up
r * phi_i when the arm moves, so pulley i acts on phi_i through the elasto-backlash.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable

import numpy as np

from cdra_gym.physics.chain import Chain, joint_jacobian, pivots, tip
from cdra_gym.physics.params import ArmParams

COUPLING = np.tril(np.ones((3, 3)))
"""phi = COUPLING @ q: the cable coupling matrix (cable C, B, A against joints C, B, A)."""

JOINTS = np.eye(3) - np.eye(3, k=-1)
"""q = JOINTS @ phi: the inverse of COUPLING, relative joint angles from absolute link angles."""


def absolute_angles(q: np.ndarray) -> np.ndarray:
    """Absolute link angles phi (rad) from relative joint angles q (rad); works on (..., 3)."""
    return np.cumsum(np.asarray(q, dtype=float), axis=-1)


def forward_kinematics(q: np.ndarray, params: ArmParams | None = None) -> np.ndarray:
    """End-effector position (m) for joint angles q (rad); q may have shape (3,) or (N, 3)."""
    p = params or ArmParams()
    return tip(absolute_angles(q), p.link_length)


def joint_positions(q: np.ndarray, params: ArmParams | None = None) -> np.ndarray:
    """Positions (m) of the base, the pivots of C, B, A and the end effector: shape (5, 2)."""
    p = params or ArmParams()
    return pivots(absolute_angles(q), p.link_length)


def jacobian(q: np.ndarray, params: ArmParams | None = None) -> np.ndarray:
    """d(ee)/dq, shape (2, 3)."""
    p = params or ArmParams()
    return joint_jacobian(absolute_angles(q), p.link_length)


def inverse_kinematics(
    target: np.ndarray,
    params: ArmParams | None = None,
    q0: np.ndarray | None = None,
    iterations: int = 200,
    tol: float = 1e-10,
    strict: bool = True,
) -> np.ndarray:
    """Joint angles (rad) within the joint limits that put the end effector at target (m).

    Damped least squares from q0 (default: home), with the limits enforced by clipping. Raises ValueError when the target is not reached to
    1e-6 m (outside the workspace), unless strict is False: then the closest reach is returned.
    The paper's rhombus vertex (1.2, 0) lies on the workspace boundary: it needs every joint at its
    limit.
    """
    p = params or ArmParams()
    target = np.asarray(target, dtype=float)
    if target.shape != (2,) or not np.all(np.isfinite(target)):
        raise ValueError(f"IK target must be a finite (2,) array, got {target!r}")
    lim = p.joint_limit
    first = np.zeros(3) if q0 is None else np.clip(np.asarray(q0, dtype=float), -lim, lim)
    # the stretched arm is singular along itself, and the mirror image of a pose reaches the mirror
    # image of its point: fall back to those starts
    starts = [first, -first, np.array([0.4, -0.4, 0.4]), np.array([-0.4, 0.4, -0.4]), np.array([0.3, 0.3, 0.3])]
    # Near the joint limits the clipped iteration can stall far from a reachable target; only then
    # (no start above within 1e-6 m) do the corners, edges and faces of the joint box, shrunk a
    # little, start it elsewhere.
    extra = [0.95 * lim * np.array(g) for g in itertools.product((1.0, 0.0, -1.0), repeat=3) if any(g)]
    best, best_err = first, np.inf
    for i, q in enumerate(starts + extra):
        if i == len(starts) and best_err <= 1e-6:
            break
        q = _solve_ik(target, p, q.copy(), iterations, tol)
        err = float(np.linalg.norm(target - forward_kinematics(q, p)))
        if err < best_err:
            best, best_err = q, err
        if err <= 1e-9:
            break
    if strict and best_err > 1e-6:
        raise ValueError(
            f"target {target.tolist()} is outside the workspace (closest reach {best_err * 1e3:.2f} mm away "
            f"with joint limits +-{lim:.3f} rad)"
        )
    return best


def reach_residuals(points: np.ndarray, params: ArmParams | None = None) -> np.ndarray:
    """How far (m) each of ``points`` (N, 2) is from the nearest end-effector position found
    within the joint limits: below 1e-6 m inside the workspace; outside it, an upper bound on the
    distance to the workspace (the clipped iteration can stop short of the nearest pose).

    Damped least squares on all points at once from the home pose; the few points that do not
    converge so (near the boundary of the workspace) go through ``inverse_kinematics`` with its
    other starts, from the pose found for their neighbour.
    """
    p = params or ArmParams()
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    lim, length = p.joint_limit, p.link_length
    q = np.zeros((len(pts), 3))
    for _ in range(60):
        phi = np.cumsum(q, axis=1)
        err = pts - tip(phi, length)
        jac = joint_jacobian(phi, length)
        jjt = jac @ jac.transpose(0, 2, 1) + 1e-5 * np.eye(2)
        q = np.clip(q + (jac.transpose(0, 2, 1) @ np.linalg.solve(jjt, err[..., None]))[..., 0], -lim, lim)
    res = np.linalg.norm(pts - forward_kinematics(q, p), axis=1)
    for i in np.flatnonzero(res > 1e-6):
        q0 = q[i - 1] if i > 0 else None
        q[i] = inverse_kinematics(pts[i], p, q0=q0, strict=False)
        res[i] = float(np.linalg.norm(pts[i] - forward_kinematics(q[i], p)))
    return res


def _solve_ik(target: np.ndarray, p: ArmParams, q: np.ndarray, iterations: int, tol: float) -> np.ndarray:
    lim = p.joint_limit
    lam = 1e-5
    last = np.inf
    for _ in range(iterations):
        err = target - forward_kinematics(q, p)
        size = float(err @ err)
        if size < tol**2 or size > 0.999 * last:  # converged, or stalled against the limits
            break
        last = size
        jac = jacobian(q, p)
        dq = jac.T @ np.linalg.solve(jac @ jac.T + lam * np.eye(2), err)
        q = np.clip(q + dq, -lim, lim)
    return q


def gravity_torques(q: np.ndarray, params: ArmParams | None = None) -> np.ndarray:
    """Generalised gravity torque (N m) on the absolute angles (phi_C, phi_B, phi_A).

    Each cable must supply minus this to hold the arm still: it is what the pulleys carry.
    """
    p = params or ArmParams()
    return _chain(p).gravity_torques(absolute_angles(q), p.gravity)


@functools.lru_cache(maxsize=64)
def _chain(params: ArmParams) -> Chain:
    """``Chain.of_arm`` of a (frozen, hashable) ArmParams, built once: controllers ask for the
    gravity torques at every step of their horizon."""
    return Chain.of_arm(params)


def holding_pulley_angles(q: np.ndarray, params: ArmParams | None = None) -> np.ndarray:
    """Pulley angles (rad) that hold the arm at q with the backlash taken up against the load.

    Under gravity each link rests on the side of its deadband that opposes its weight; with no load
    (gravity 0, or a link standing straight up) the same side as a horizontal arm under gravity is
    used, so the convention does not jump.
    """
    p = params or ArmParams()
    phi = absolute_angles(q)
    tau = gravity_torques(q, p)
    side = np.where(tau > 0, -1.0, 1.0)
    return phi + side * p.backlash / 2


def path_holding_angles(
    points: np.ndarray,
    params: ArmParams | None = None,
    q0: np.ndarray | None = None,
    strict: bool = False,
    ik: Callable[[np.ndarray, np.ndarray | None], np.ndarray | None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles (N, 3) along a path of end-effector points (N, 2) and the pulley angles that
    hold them (``holding_pulley_angles``), both in rad: what the pulleys must do for the arm to
    follow the path quasi-statically.

    Each point's inverse kinematics starts from the pose found for the point before (``q0`` for
    the first; None: ``inverse_kinematics``' own starts), so the pose follows the path
    continuously. A point out of reach takes its closest pose, or, with ``strict``, NaN rows (the
    next point starts from the last pose reached). ``ik(point, q_start)`` replaces the per-point
    solve (None for a point it cannot reach).
    """
    p = params or ArmParams()
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    q_all = np.full((len(pts), 3), np.nan)
    u_all = np.full((len(pts), 3), np.nan)
    q = None if q0 is None else np.asarray(q0, dtype=float)
    for i, point in enumerate(pts):
        if ik is not None:
            found = ik(point, q)
        elif strict:
            try:
                found = inverse_kinematics(point, p, q0=q)
            except ValueError:  # out of reach
                found = None
        else:
            found = inverse_kinematics(point, p, q0=q, strict=False)
        if found is None:
            continue
        q = np.asarray(found, dtype=float)
        q_all[i], u_all[i] = q, holding_pulley_angles(q, p)
    return q_all, u_all


def pulley_positions(params: ArmParams | None = None) -> np.ndarray:
    """Where the three base pulleys C, B, A sit, left of the base, in m: shape (3, 2).

    Only the renderer uses them: with equal radii the routing makes each cable act on the absolute
    angle of its link wherever its pulley is.
    """
    p = params or ArmParams()
    x = -1.5 * p.pulley_radius
    return np.array([[x, (1 - i) * 2.5 * p.pulley_radius] for i in range(3)])
