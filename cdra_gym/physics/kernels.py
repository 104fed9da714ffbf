"""The plant's inner loop, compiled by numba: one call steps every arm of a batch by one control step.

The one implementation of the cable solve and the post-stabilisation (docs/physics.md, "How the
plant integrates it"); ``ArmSim`` is a batch of one. Each arm is a row of three arrays: ``consts``
(its parameters, the ``C_*`` columns, written once at reset), ``state`` (the ``S_*`` columns, written
by the kernel) and ``ptrs`` (the addresses of its pymunk space and bodies). Within a control step
the pulleys turn at constant speed; each of the arm's ``pymunk_steps`` steps of length h solves the
cable torques implicitly (``_cable_torques``), lets pymunk step the bodies (``cpSpaceStep``, through
``cdra_gym.physics._chipmunk``) and projects them back onto the chain (``_project``).

Run with ``NUMBA_DISABLE_JIT=1`` to debug the same source as plain Python. Compiled functions are
cached on disk (numba's ``cache=True``, in ``__pycache__``), so only the first import on a machine
pays for the compilation (docs/physics.md, "Speed").
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cdra_gym.physics import _jitcache
from cdra_gym.physics._chipmunk import (
    GET_ANGLE,
    GET_POSITION,
    GET_SPIN,
    GET_VELOCITY,
    SET_ANGLE,
    SET_POSITION,
    SET_SPIN,
    SET_TORQUE,
    SET_VELOCITY,
    SPACE_STEP,
    call_f,
    call_ff,
    get_f,
    get_ff,
)

# Full Newton steps tried before the line search takes over (a stiff damper's force is linear only
# in a narrow band of speeds, which full steps can jump across back and forth).
FULL_STEPS = 4
MAX_ELEMENTS = 12  # both sides of three cables and three joints
# Newton iterations of the implicit cable solve; the law is piecewise linear, so the iteration is
# exact once the elements' regions (slack, elastic, slipping; a stop free or pushing) stop
# changing, usually after 1 or 2.
NEWTON_ITERATIONS = 12
# A solve still short of LOOSE_TOLERANCE times its tolerance after NEWTON_ITERATIONS goes on, up to
# MAX_NEWTON_ITERATIONS (room for every element's 4 regions after the full steps; the exact line
# search cannot cycle). A solve cut short leaves the torques of regions it has not settled in,
# which can be thousands of N m: two cables slipping, one joint on its stop and another nearing its
# own, at the paper's defaults, needed 13, and cut at 12 tore the arm apart within two control
# steps (tests/test_cables.py). A solve within the loose tolerance at 12 stops there, as it did
# before the extension (the recorded trajectories replay bit for bit).
LOOSE_TOLERANCE = 1e6
MAX_NEWTON_ITERATIONS = FULL_STEPS + 4 * MAX_ELEMENTS
# A deadband edge or stop farther away than the link could travel in a step at its speed plus this
# (rad/s) cannot engage within the step and is left out of the solve.
REACH_SPEED = 200.0

# ---------------------------------------------------------------------- row layouts
# consts: the chain's mass metric and gravity levers (``chain.Chain.metric``, ``ArmBodies.gravity_row``),
# the element laws, each body's centre-of-gravity reach, mass and moment, and the geometry and servo
C_METRIC = 0
C_LEVER = 6
C_BETA, C_K, C_C, C_CAP, C_EDGE, C_LIM, C_STOP = range(9, 16)
C_REACH = 16
C_MASS = 19
C_MOMENT = 22
C_LENGTH, C_HALF, C_DT, C_RATE, C_RANGE, C_STEPS = range(25, 31)
N_CONSTS = 31
# state: link angles and rates, pulley angles and speeds, cable torques, the last pymunk step's
# flags (cable pulled, cable at its cap, stop pushed; 1.0 or 0.0), the tip, time, pulley work and
# a flag set when the arm's state stopped being finite
S_PHI = 0
S_OMEGA = 3
S_PULLEY = 6
S_PULLEY_VEL = 9
S_CABLE = 12
S_PULLED = 15
S_SLIPPED = 18
S_PUSHED = 21
S_EE = 24
S_TIME, S_WORK, S_DIVERGED = 26, 27, 28
N_STATE = 29
# ptrs: the arm's pymunk space, then links C, B, A
P_SPACE, P_BODY = 0, 1


# ---------------------------------------------------------------------- small linear algebra
@numba.njit(cache=True, inline="always")
def _solve3(a00, a01, a02, a10, a11, a12, a20, a21, a22, b0, b1, b2):
    """Cramer's rule for a 3x3 system (the mass matrix here is symmetric positive definite)."""
    c0 = a11 * a22 - a12 * a21
    c1 = a10 * a22 - a12 * a20
    c2 = a10 * a21 - a11 * a20
    det = a00 * c0 - a01 * c1 + a02 * c2
    x0 = (b0 * c0 - a01 * (b1 * a22 - a12 * b2) + a02 * (b1 * a21 - a11 * b2)) / det
    x1 = (a00 * (b1 * a22 - a12 * b2) - b0 * c1 + a02 * (a10 * b2 - b1 * a20)) / det
    x2 = (a00 * (a11 * b2 - b1 * a21) - a01 * (a10 * b2 - b1 * a20) + b0 * c2) / det
    return x0, x1, x2


# ---------------------------------------------------------------------- the element law
@numba.njit(cache=True, inline="always")
def _pull(e2, alpha, c, cap, h):
    """An element's force for the penetration e2 it ends the step with, and its region: 0 slack,
    1 rising with e2 (spring and damper), 2 leaving the edge within the step (a constant), 3 at
    the cap. The discrete law f = clip(alpha + c e2+ / h, 0, F) of ``_element_forces``."""
    if e2 > 0.0:
        f = alpha + c * e2 / h
        if f <= 0.0:
            return 0.0, 0
        if f >= cap:
            return cap, 3
        return f, 1
    if alpha <= 0.0:
        return 0.0, 0
    return (alpha if alpha < cap else cap), 2


@numba.njit(cache=True, inline="always")
def _element_forces(x0, x1, x2, eg, el, n, n_cable, h, tau, jac, cable):
    """Generalised torques ``tau`` of the n elements on the absolute angles for link speeds x,
    the derivative ``jac`` of minus those torques with respect to x (3x3, row-major, symmetric),
    and the regions the elements are in (returned, two bits each), which tell whether a Newton
    step stayed in the piecewise-linear pieces it was computed in; ``cable`` gets the torques of
    the first ``n_cable`` elements alone (the cables).

    Each element (a row of ``eg``, its speed direction g, and of ``el``: s, v_edge, e1, alpha, c,
    cap, and the links g weighs +1 and -1 (the same twice for a single link)) is a deadband side of a cable or a joint stop, acting on the speed v = g . x. Its
    penetration beyond the edge goes from e1 to e2 = e1 + h s (v - v_edge) over the step; the
    spring acts on e1, the damper on the change of the positive part of the penetration:
    f = clip(min(k e1+, F) + c (e2+ - e1+) / h, 0, F) = clip(alpha + c e2+ / h, 0, F). This is
    continuous in every parameter and in v, and it stops a link that reaches the edge within a step
    right there (the inelastic limit) when c h dwarfs its inertia; a joint stop is the same law
    with no spring, no cap and a damper that makes it rigid."""
    t0 = t1 = t2 = 0.0
    for m in range(9):
        jac[m] = 0.0
    regions = 0
    cabled = False
    for k in range(n):
        if k == n_cable:
            cable[0], cable[1], cable[2] = t0, t1, t2
            cabled = True
        g0, g1, g2 = eg[k, 0], eg[k, 1], eg[k, 2]
        s, v_edge, e1, alpha, c, cap = el[k, 0], el[k, 1], el[k, 2], el[k, 3], el[k, 4], el[k, 5]
        regions <<= 2
        f, region = _pull(e1 + h * (s * (g0 * x0 + g1 * x1 + g2 * x2) - v_edge), alpha, c, cap, h)
        if not region:
            continue
        regions |= region
        if region == 1:
            # c g g^T: the element acts on one link's angle (a cable, joint C's stop) or on the
            # difference of two (the other stops); the entries are c times g_a g_b = +-1
            a = int(el[k, 6])
            jac[4 * a] += c
            if a != int(el[k, 7]):
                b = int(el[k, 7])
                jac[4 * b] += c
                jac[3 * a + b] -= c
                jac[3 * b + a] -= c
        sf = s * f
        t0 -= sf * g0
        t1 -= sf * g1
        t2 -= sf * g2
    tau[0], tau[1], tau[2] = t0, t1, t2
    if not cabled:
        cable[0], cable[1], cable[2] = t0, t1, t2
    return regions


@numba.njit(cache=True, inline="always")
def _slope_along(t, lines, n_lines, g0, curvature, h):
    """The derivative of the line search's function along d at t, and its rate of change past t."""
    pull, rate = 0.0, 0.0
    for k in range(n_lines):
        row = lines[k]
        gx, gd, s, v_edge, e1, alpha, c, cap = row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7]
        f, region = _pull(e1 + h * (s * (gx + t * gd) - v_edge), alpha, c, cap, h)
        if region == 1:
            rate += c * gd * gd
        pull += s * f * gd
    return g0 + t * curvature + h * pull, curvature + h * rate


@numba.njit(cache=True, inline="always")
def _line_search(x, d, r, mass, tau, eg, el, n, h, lines, kinks):
    """x + t d with t minimising, along d, the convex function whose gradient is the residual
    M x - b - h tau(x) (each element's force rises with the speed it acts on, so the residual is
    monotone): its derivative along d is piecewise linear in t, with kinks where an element
    changes region, so the minimum is found exactly by walking the kinks. Writes x in place."""
    md0 = mass[0] * d[0] + mass[1] * d[1] + mass[2] * d[2]
    md1 = mass[3] * d[0] + mass[4] * d[1] + mass[5] * d[2]
    md2 = mass[6] * d[0] + mass[7] * d[1] + mass[8] * d[2]
    curvature = d[0] * md0 + d[1] * md1 + d[2] * md2
    g0 = d[0] * r[0] + d[1] * r[1] + d[2] * r[2] + h * (d[0] * tau[0] + d[1] * tau[1] + d[2] * tau[2])
    # along the line each element sees the speed gx + t gd; its pull projected on d is -s f gd
    n_lines, n_kinks = 0, 0
    for k in range(n):
        gd = eg[k, 0] * d[0] + eg[k, 1] * d[1] + eg[k, 2] * d[2]
        if gd == 0.0:
            continue
        gx = eg[k, 0] * x[0] + eg[k, 1] * x[1] + eg[k, 2] * x[2]
        s, v_edge, e1, alpha, c, cap = el[k, 0], el[k, 1], el[k, 2], el[k, 3], el[k, 4], el[k, 5]
        row = lines[n_lines]
        row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7] = gx, gd, s, v_edge, e1, alpha, c, cap
        n_lines += 1
        # speeds where e2 = 0, where the force leaves 0 and where it reaches the cap
        for which in range(3):
            e2 = 0.0 if which == 0 else (-alpha * h / c if which == 1 else (cap - alpha) * h / c)
            if 0.0 <= e2 < math.inf:
                t = (((e2 - e1) / h + v_edge) * s - gx) / gd
                if t > 0.0:
                    kinks[n_kinks] = t
                    n_kinks += 1
    # insertion sort: a handful of kinks (numba's array sort costs microseconds on so few)
    for m in range(1, n_kinks):
        v = kinks[m]
        j = m - 1
        while j >= 0 and kinks[j] > v:
            kinks[j + 1] = kinks[j]
            j -= 1
        kinks[j + 1] = v
    t_prev, g_prev = 0.0, _slope_along(0.0, lines, n_lines, g0, curvature, h)[0]
    for m in range(n_kinks):
        t = kinks[m]
        g = _slope_along(t, lines, n_lines, g0, curvature, h)[0]
        if g >= 0.0:
            t_star = t_prev + (t - t_prev) * (-g_prev) / (g - g_prev) if g > g_prev else t
            x[0], x[1], x[2] = x[0] + t_star * d[0], x[1] + t_star * d[1], x[2] + t_star * d[2]
            return
        t_prev, g_prev = t, g
    # past the last kink the derivative is linear in t
    rate = _slope_along(t_prev + 1.0, lines, n_lines, g0, curvature, h)[1]
    t_star = t_prev - g_prev / rate
    x[0], x[1], x[2] = x[0] + t_star * d[0], x[1] + t_star * d[1], x[2] + t_star * d[2]


# ---------------------------------------------------------------------- the cable solve
@numba.njit(cache=True, inline="always")
def _cable_torques(cst, st, u0, u1, u2, h, work, out_tau, out_cable, owners):
    """The cable torques of the next pymunk step of length h, solved implicitly; returns the
    regions of the solution and the number of elements (their owners in ``owners``).

    pymunk first moves the bodies with their present speeds (phi1 = phi + h omega), then
    updates the speeds with the forces at phi1. So the spring acts on the penetration at phi1
    and the damper on the change of the penetration over the next step, which depends on the
    new link speeds omega': the momentum balance of the chain in its absolute link angles,

        M(phi1) (omega' - omega) = h (Q(phi1, omega) + tau(omega')),

    with Q gravity, the centripetal terms (``cdra_gym.physics.chain``) and the joint friction, is solved for omega' by
    Newton's method (tau_i depends on omega'_i alone, piecewise linearly and monotonically, so
    the solution is unique). The damper's implicit treatment is what keeps a stiff, heavily
    damped cable stable at a step far longer than its microsecond inertial mode: the link then
    moves with its pulley, as the damper makes it.
    """
    eg, el, tau, jac, x, d, r, mass, lines, kinks, seen = work[:11]
    p0, p1, p2 = st[S_PHI], st[S_PHI + 1], st[S_PHI + 2]
    w0, w1, w2 = st[S_OMEGA], st[S_OMEGA + 1], st[S_OMEGA + 2]
    k0, k1, k2 = cst[C_METRIC], cst[C_METRIC + 1], cst[C_METRIC + 2]
    k01, k02, k12 = cst[C_METRIC + 3], cst[C_METRIC + 4], cst[C_METRIC + 5]
    c01, c02, c12 = math.cos(p0 - p1), math.cos(p0 - p2), math.cos(p1 - p2)
    s01, s02, s12 = math.sin(p0 - p1), math.sin(p0 - p2), math.sin(p1 - p2)
    m01, m02, m12 = k01 * c01, k02 * c02, k12 * c12
    beta, k, c, cap, edge = cst[C_BETA], cst[C_K], cst[C_C], cst[C_CAP], cst[C_EDGE]
    lim, stop = cst[C_LIM], cst[C_STOP]
    q0, q1, q2 = w0, w1 - w0, w2 - w1
    # generalised forces on the absolute angles: gravity, centripetal, joint friction
    f0 = -cst[C_LEVER] * math.cos(p0) - k01 * s01 * w1 * w1 - k02 * s02 * w2 * w2 - beta * (q0 - q1)
    f1 = -cst[C_LEVER + 1] * math.cos(p1) + k01 * s01 * w0 * w0 - k12 * s12 * w2 * w2 - beta * (q1 - q2)
    f2 = -cst[C_LEVER + 2] * math.cos(p2) + k02 * s02 * w0 * w0 + k12 * s12 * w1 * w1 - beta * q2
    b0 = k0 * w0 + m01 * w1 + m02 * w2 + h * f0
    b1 = m01 * w0 + k1 * w1 + m12 * w2 + h * f1
    b2 = m02 * w0 + m12 * w1 + k2 * w2 + h * f2

    # The elements, each a unilateral law on a speed g . omega': both sides of each cable's
    # deadband and of each joint's stops. A side that cannot engage within the step (its
    # edge farther than the link could travel) is left out.
    reach = h * (abs(w0) + abs(w1) + abs(w2) + REACH_SPEED)
    x[0], x[1], x[2] = w0, w1, w2  # Newton starts from the present speeds, the solution of the last step
    n = 0
    for i in range(3):
        dev = st[S_PHI + i] - (u0 if i == 0 else (u1 if i == 1 else u2))
        udot = st[S_PULLEY_VEL + i]
        for side in range(2):
            s = 1.0 if side == 0 else -1.0
            e1 = s * dev - edge
            if e1 < -reach - h * abs(udot):
                continue
            e1p = e1 if e1 > 0.0 else 0.0
            spring = k * e1p if k * e1p < cap else cap
            eg[n, 0], eg[n, 1], eg[n, 2] = 0.0, 0.0, 0.0
            eg[n, i] = 1.0
            el[n, 0], el[n, 1], el[n, 2] = s, s * udot, e1
            el[n, 3], el[n, 4], el[n, 5] = spring - c * e1p / h, c, cap
            el[n, 6], el[n, 7] = i, i
            owners[n] = i
            n += 1
    n_cable = n
    for j in range(3):
        q = st[S_PHI + j] - (st[S_PHI + j - 1] if j else 0.0)
        for side in range(2):
            s = 1.0 if side == 0 else -1.0
            e1 = s * q - lim
            if e1 < -reach:
                continue
            # a hard stop: no further penetration, none undone (the projection does that)
            eg[n, 0], eg[n, 1], eg[n, 2] = 0.0, 0.0, 0.0
            eg[n, j] = 1.0
            if j:
                eg[n, j - 1] = -1.0
            el[n, 0], el[n, 1], el[n, 2] = s, 0.0, e1
            el[n, 3], el[n, 4], el[n, 5] = -stop * (e1 if e1 > 0.0 else 0.0) / h, stop, math.inf
            el[n, 6], el[n, 7] = j, (j - 1 if j else j)
            owners[n] = 3 + j
            n += 1
    mass[0], mass[1], mass[2] = k0, m01, m02
    mass[3], mass[4], mass[5] = m01, k1, m12
    mass[6], mass[7], mass[8] = m02, m12, k2
    regions = _element_forces(x[0], x[1], x[2], eg, el, n, n_cable, h, tau, jac, out_cable)
    scale = 1e-12 * (abs(b0) + abs(b1) + abs(b2) + h * (abs(tau[0]) + abs(tau[1]) + abs(tau[2])) + 1e-300)
    full = True
    seen[0] = regions
    n_seen = 1
    for it in range(MAX_NEWTON_ITERATIONS):
        x0, x1, x2 = x[0], x[1], x[2]
        r[0] = k0 * x0 + m01 * x1 + m02 * x2 - b0 - h * tau[0]
        r[1] = m01 * x0 + k1 * x1 + m12 * x2 - b1 - h * tau[1]
        r[2] = m02 * x0 + m12 * x1 + k2 * x2 - b2 - h * tau[2]
        size = abs(r[0]) + abs(r[1]) + abs(r[2])
        if size <= scale or (it >= NEWTON_ITERATIONS and size <= LOOSE_TOLERANCE * scale):
            break
        # Newton direction, exact within the present regions of the piecewise-linear laws
        d[0], d[1], d[2] = _solve3(
            k0 + h * jac[0],
            m01 + h * jac[1],
            m02 + h * jac[2],
            m01 + h * jac[3],
            k1 + h * jac[4],
            m12 + h * jac[5],
            m02 + h * jac[6],
            m12 + h * jac[7],
            k2 + h * jac[8],
            -r[0],
            -r[1],
            -r[2],
        )
        if full:
            # a full step first: where it lands in the regions it was computed in, it is exact
            x[0], x[1], x[2] = x0 + d[0], x1 + d[1], x2 + d[2]
            landed = _element_forces(x[0], x[1], x[2], eg, el, n, n_cable, h, tau, jac, out_cable)
            if landed == regions:
                break
            # back in regions already seen: the steps would cycle, the line search cannot
            known = False
            for m in range(n_seen):
                known = known or seen[m] == landed
            full = not known and it + 1 < FULL_STEPS
            seen[n_seen] = landed
            n_seen += 1
            regions = landed
        else:  # regions keep changing: the exact line search cannot cycle
            _line_search(x, d, r, mass, tau, eg, el, n, h, lines, kinks)
            regions = _element_forces(x[0], x[1], x[2], eg, el, n, n_cable, h, tau, jac, out_cable)
    out_tau[0], out_tau[1], out_tau[2] = tau[0], tau[1], tau[2]
    return regions, n


# ---------------------------------------------------------------------- post-stabilisation
@numba.njit(cache=True, inline="always")
def _project(fn, ptr, cst, st, h):
    """Position-level correction after each pymunk step of length h (post-stabilisation).

    The constraints in the pymunk space act on velocities only (their bias, which would turn a
    position error into a velocity and so into kinetic energy, is capped). The positions follow
    here instead, without adding energy:

    * the link rates are the projection of pymunk's body velocities onto the chain that is
      orthogonal in the mass metric, which completes pymunk's pivot solve: the 3x3 normal
      equations (J^T M J) w = J^T M v, body i's velocity being sum_{j<i} L w_j n_j + r_i w_i n_i;
    * the link angles advance with those new rates (phi' = phi + h omega'): the position update
      that makes the cable law's energy books close (docs/physics.md);
    * a relative angle past +-joint_limit is put back on the limit (the stops in the cable solve
      keep it there; this only removes rounding);
    * every body is put where its angle says along the chain (the pivots coincide) and given the
      velocity its link rates imply.
    """
    ba, bb, bc = ptr[P_BODY], ptr[P_BODY + 1], ptr[P_BODY + 2]
    p0, p1, p2 = get_f(fn[GET_ANGLE], ba), get_f(fn[GET_ANGLE], bb), get_f(fn[GET_ANGLE], bc)
    vax, vay = get_ff(fn[GET_VELOCITY], ba)
    vbx, vby = get_ff(fn[GET_VELOCITY], bb)
    vcx, vcy = get_ff(fn[GET_VELOCITY], bc)
    c01, c02, c12 = math.cos(p0 - p1), math.cos(p0 - p2), math.cos(p1 - p2)
    n00, n01 = -math.sin(p0), math.cos(p0)
    n10, n11 = -math.sin(p1), math.cos(p1)
    n20, n21 = -math.sin(p2), math.cos(p2)
    # J^T M v: each body's momentum projected on the directions its velocity depends on
    ma, mb, mc = cst[C_MASS], cst[C_MASS + 1], cst[C_MASS + 2]
    la, lb, lc = ma * vax, mb * vbx, mc * vcx
    ya, yb, yc = ma * vay, mb * vby, mc * vcy
    r0, r1, r2 = cst[C_REACH], cst[C_REACH + 1], cst[C_REACH + 2]
    length = cst[C_LENGTH]
    i0, i1, i2 = cst[C_MOMENT], cst[C_MOMENT + 1], cst[C_MOMENT + 2]
    rhs0 = r0 * (n00 * la + n01 * ya) + length * (n00 * (lb + lc) + n01 * (yb + yc)) + i0 * get_f(fn[GET_SPIN], ba)
    rhs1 = r1 * (n10 * lb + n11 * yb) + length * (n10 * lc + n11 * yc) + i1 * get_f(fn[GET_SPIN], bb)
    rhs2 = r2 * (n20 * lc + n21 * yc) + i2 * get_f(fn[GET_SPIN], bc)
    k0, k1, k2 = cst[C_METRIC], cst[C_METRIC + 1], cst[C_METRIC + 2]
    m01, m02, m12 = cst[C_METRIC + 3] * c01, cst[C_METRIC + 4] * c02, cst[C_METRIC + 5] * c12
    om0, om1, om2 = _solve3(k0, m01, m02, m01, k1, m12, m02, m12, k2, rhs0, rhs1, rhs2)

    lim, half = cst[C_LIM], cst[C_HALF]
    prev_phi = 0.0
    px, py = length, 0.0
    vx, vy = 0.0, 0.0
    for i in range(3):
        body = ptr[P_BODY + i]
        w = om0 if i == 0 else (om1 if i == 1 else om2)
        phi = st[S_PHI + i] + h * w
        q = phi - prev_phi
        if q > lim or q < -lim:
            phi = prev_phi + (lim if q > 0 else -lim)
        prev_phi = phi
        st[S_PHI + i] = phi
        r = cst[C_REACH + i]
        c, s = math.cos(phi), math.sin(phi)
        call_f(fn[SET_ANGLE], body, phi)
        call_ff(fn[SET_POSITION], body, px + half * c, py + half * s)
        call_ff(fn[SET_VELOCITY], body, vx - w * r * s, vy + w * r * c)
        call_f(fn[SET_SPIN], body, w)
        px, py = px + length * c, py + length * s
        vx, vy = vx - w * length * s, vy + w * length * c
    st[S_OMEGA], st[S_OMEGA + 1], st[S_OMEGA + 2] = om0, om1, om2


# ---------------------------------------------------------------------- one control step
@numba.njit(cache=True)
def new_work():
    """Scratch arrays of the cable solve, allocated once per call of ``step_arms``."""
    return (
        np.empty((MAX_ELEMENTS, 3)),  # eg
        np.empty((MAX_ELEMENTS, 8)),  # el
        np.empty(3),  # tau
        np.empty(9),  # jac
        np.empty(3),  # x
        np.empty(3),  # d
        np.empty(3),  # r
        np.empty(9),  # mass
        np.empty((MAX_ELEMENTS, 8)),  # lines
        np.empty(3 * MAX_ELEMENTS),  # kinks
        np.empty(MAX_NEWTON_ITERATIONS + 1, dtype=np.int64),  # seen
        np.empty(3),  # the cable solve's torques
        np.empty(3),  # the cables' torques alone
        np.empty(MAX_ELEMENTS, dtype=np.int64),  # the elements' owners
        np.empty(N_SCRATCH),  # an arm's scratch row
    )


# an arm's scratch of a control step, carried across its pymunk steps (``SC_*`` columns):
# the pulleys' moves, the pulley work, the last solve's regions, element count, cable torques and
# element owners
SC_MOVE, SC_POWER, SC_REGIONS, SC_NEL, SC_CABLE, SC_OWNERS = 0, 3, 4, 5, 6, 9
N_SCRATCH = 9 + MAX_ELEMENTS + 6
"""... and 6 more for the envs' step (``cdra_gym.envs._kernels``): the clipped action, the pulleys before."""


@numba.njit(cache=True, inline="always")
def begin_step(st, cst, target, sc):
    """Start an arm's control step: each pulley's move towards its target (the single clipping
    rule of the plant, ``cdra_gym.physics.actuation.pulley_move``: the target clipped to the
    range, the move to the rate limit) and its constant speed over the step."""
    dt, rng, rate = cst[C_DT], cst[C_RANGE], cst[C_RATE]
    for i in range(3):
        t = target[i]
        t = -rng if t < -rng else (rng if t > rng else t)
        move = t - st[S_PULLEY + i]
        sc[SC_MOVE + i] = -rate if move < -rate else (rate if move > rate else move)
        st[S_PULLEY_VEL + i] = sc[SC_MOVE + i] / dt
    sc[SC_POWER] = 0.0


@numba.njit(cache=True, inline="always")
def solve_substep(fn, ptr, cst, st, sc, j, work):
    """Before pymunk step j of the control step: the cable torques (implicit), applied to the
    bodies, and the pulleys' work over the step."""
    tau, cable, owners = work[11], work[12], work[13]
    n = int(cst[C_STEPS])
    h = cst[C_DT] / n
    r0, r1, r2 = st[S_PULLEY_VEL], st[S_PULLEY_VEL + 1], st[S_PULLEY_VEL + 2]
    t = j * h  # the pulleys turn at a constant speed over the control step
    regions, n_el = _cable_torques(
        cst,
        st,
        st[S_PULLEY] + t * r0,
        st[S_PULLEY + 1] + t * r1,
        st[S_PULLEY + 2] + t * r2,
        h,
        work,
        tau,
        cable,
        owners,
    )
    call_f(fn[SET_TORQUE], ptr[P_BODY], tau[0])
    call_f(fn[SET_TORQUE], ptr[P_BODY + 1], tau[1])
    call_f(fn[SET_TORQUE], ptr[P_BODY + 2], tau[2])
    sc[SC_POWER] += h * (cable[0] * r0 + cable[1] * r1 + cable[2] * r2)
    sc[SC_REGIONS], sc[SC_NEL] = regions, n_el
    for i in range(3):
        sc[SC_CABLE + i] = cable[i]
    for m in range(n_el):
        sc[SC_OWNERS + m] = owners[m]


@numba.njit(cache=True, inline="always")
def end_step(fn, ptr, cst, st, sc):
    """Finish an arm's control step: the cable torques and flags of its last pymunk step, the
    pulley work, the pulleys' new angles, the tip and the time. Returns True where the state
    stopped being finite (also flagged in the row's S_DIVERGED)."""
    # which cables pulled, which pulled with the cap F (region 3, the only way a force reaches F)
    # and which stops pushed, from the regions of the last solve
    regions, n_el = int(sc[SC_REGIONS]), int(sc[SC_NEL])
    for i in range(3):
        st[S_CABLE + i] = sc[SC_CABLE + i]
        st[S_PULLED + i] = 0.0
        st[S_SLIPPED + i] = 0.0
        st[S_PUSHED + i] = 0.0
    for m in range(n_el):
        region = (regions >> (2 * (n_el - 1 - m))) & 3  # the first element is packed highest
        if not region:
            continue
        owner = int(sc[SC_OWNERS + m])
        if owner < 3:
            st[S_PULLED + owner] = 1.0
            if region == 3:
                st[S_SLIPPED + owner] = 1.0
        else:
            st[S_PUSHED + owner - 3] = 1.0
    st[S_WORK] += sc[SC_POWER]
    for i in range(3):
        st[S_PULLEY + i] = st[S_PULLEY + i] + sc[SC_MOVE + i]
    tip(fn, ptr, cst, st)
    st[S_TIME] += cst[C_DT]
    finite = True
    for i in range(3):
        finite = finite and math.isfinite(st[S_PHI + i]) and math.isfinite(st[S_OMEGA + i])
    st[S_DIVERGED] = 0.0 if finite else 1.0
    return not finite


@numba.njit(cache=True)
def step_grouped(fn, spaces, order, starts, ptrs, consts, states, scratch, work):
    """The pymunk steps of one control step for groups of arms that share a pymunk space (and so
    one pymunk step length; ``SpacePool``): group g is the arms ``order[starts[g]:starts[g + 1]]``
    in ``spaces[g]``. Each pymunk step solves every arm's cables, steps the space once and projects
    every arm; the arms' steps must have been begun (``begin_step``) and are ended by the caller."""
    for g in range(spaces.shape[0]):
        lo, hi = starts[g], starts[g + 1]
        if hi <= lo:
            continue
        first = order[lo]
        n = int(consts[first, C_STEPS])
        h = consts[first, C_DT] / n
        for j in range(n):
            for m in range(lo, hi):
                k = order[m]
                solve_substep(fn, ptrs[k], consts[k], states[k], scratch[k], j, work)
            call_f(fn[SPACE_STEP], spaces[g], h)
            for m in range(lo, hi):
                k = order[m]
                _project(fn, ptrs[k], consts[k], states[k], h)


@numba.njit(cache=True)
def step_one(fn, ptr, cst, st, target, work, sc):
    """Move each pulley towards its target (clipped to the range, at most the rate limit) over
    one control step and integrate the arm (its pymunk steps: the cable solve, pymunk's step, the
    projection); ``sc`` is the arm's scratch row. Returns True where the state stopped being finite."""
    begin_step(st, cst, target, sc)
    n = int(cst[C_STEPS])
    h = cst[C_DT] / n
    for j in range(n):
        solve_substep(fn, ptr, cst, st, sc, j, work)
        call_f(fn[SPACE_STEP], ptr[P_SPACE], h)
        _project(fn, ptr, cst, st, h)
    return end_step(fn, ptr, cst, st, sc)


@numba.njit(cache=True)
def tip(fn, ptr, cst, st):
    """The end effector, the far tip of link A, from its body (whose origin is the link centre)."""
    x, y = get_ff(fn[GET_POSITION], ptr[P_BODY + 2])
    pc = st[S_PHI + 2]
    half = cst[C_HALF]
    st[S_EE] = x + half * math.cos(pc)
    st[S_EE + 1] = y + half * math.sin(pc)


@numba.njit(cache=True)
def step_arms(fn, ptrs, consts, states, targets, active):
    """One control step of every active arm: row i of ``targets`` (rad) for arm i."""
    work = new_work()
    for a in range(ptrs.shape[0]):
        if active[a]:
            step_one(fn, ptrs[a], consts[a], states[a], targets[a], work, work[14])


_jitcache.refresh(__name__)  # a cache compiled from other kernel sources is flushed (see _jitcache)
