"""The CDRA plant: a pymunk world with constrained links and elasto-backlash cables.

Design (explained at length in docs/physics.md):

* Links C, B, A are dynamic pymunk bodies hinged by ``PivotJoint``s, with ``RotaryLimitJoint``
  stops at +-joint_limit and a ``DampedRotarySpring`` of zero stiffness for the joint friction.
  Position errors of the pivots and stops are removed after each pymunk step (post-stabilisation,
  ``ArmSim._project``), never turned into velocity.
* Each pulley is a position servo: it moves at most pulley_rate_limit per control step, at a
  constant speed within the step.
* Cable i is a spring-damper with a deadband (the elasto-backlash law of docs/physics.md) between
  pulley i and the absolute angle of link i, applied to link i as a torque. The torque of each
  pymunk step is solved for implicitly in the damper (``ArmSim._cable_torques``: the damper acts on
  the link speed at the end of the step, through the chain's mass matrix), and the spring acts on
  the positions pymunk integrates to, so stiff, heavily damped cables (the paper's) are stable at
  the 2.5 ms default step while soft ones ring. ``ArmParams.pymunk_steps`` picks the number of
  pymunk steps per control step from the stiffness, damping and the chain's inertia.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymunk

from cdra_gym.physics.actuation import pulley_move
from cdra_gym.physics.kinematics import absolute_angles, holding_pulley_angles
from cdra_gym.physics.params import ArmParams

# Largest correction speed (rad/s, m/s) a constraint may add: position errors are fixed in
# ArmSim._project instead, so that no constraint turns an error into kinetic energy.
_MAX_BIAS = 1e-9
# pymunk routes every attribute assignment through a Python __setattr__; the property setters
# themselves are what it ends up calling, so the hot loop calls them directly.
_SET_ANGLE = pymunk.Body.angle.fset
_SET_POSITION = pymunk.Body.position.fset
_SET_VELOCITY = pymunk.Body.velocity.fset
_SET_SPIN = pymunk.Body.angular_velocity.fset
_SET_TORQUE = pymunk.Body.torque.fset
# Newton iterations of the implicit cable solve; the law is piecewise linear, so the iteration is
# exact once the cables' regions (slack, elastic, slipping) stop changing, usually after 1 or 2.
_NEWTON_ITERATIONS = 12
# Full Newton steps tried before the line search takes over (a stiff damper's force is linear only
# in a narrow band of speeds, which full steps can jump across back and forth).
_FULL_STEPS = 4
# A deadband edge or stop farther away than the link could travel in a step at its speed plus this
# (rad/s) cannot engage within the step and is left out of the solve.
_REACH_SPEED = 200.0
# A joint within this (rad) of +-joint_limit is on its stop (the projection puts a joint that
# overshoots exactly on the limit; this only absorbs the rounding of phi_j - phi_{j-1}).
JOINT_STOP_TOLERANCE = 1e-9
# Speeds an element acts on: a cable on its link's absolute angle, a joint stop on the relative one.
_UNIT = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_JOINT = ((1.0, 0.0, 0.0), (-1.0, 1.0, 0.0), (0.0, -1.0, 1.0))
# their (index, weight) entries in the 3x3 Jacobian g g^T, row-major
_UNIT_JAC = tuple(((4 * i, 1.0),) for i in range(3))
_JOINT_JAC = tuple(tuple((3 * a + b, g[a] * g[b]) for a in range(3) for b in range(3) if g[a] * g[b]) for g in _JOINT)


@dataclass(frozen=True)
class ArmState:
    """A snapshot of the plant (all arrays are fresh copies)."""

    time: float
    """Simulated time since reset, in s."""
    ee_pos: np.ndarray
    """End-effector position (tip of link A), in m, shape (2,)."""
    joint_angles: np.ndarray
    """Relative joint angles (C vs D, B vs C, A vs B), in rad, shape (3,)."""
    joint_velocities: np.ndarray
    """Relative joint velocities, in rad/s, shape (3,)."""
    link_angles: np.ndarray
    """Absolute angles of links C, B, A, in rad, shape (3,)."""
    pulley_angles: np.ndarray
    """Pulley angles C, B, A, in rad, shape (3,)."""
    pulley_velocities: np.ndarray
    """Pulley speeds over the last control step, in rad/s, shape (3,)."""
    cable_tension: np.ndarray
    """Signed cable tension, in N: the torque the cable puts on its link divided by pulley_radius
    (positive turns the link counter-clockwise), over the last pymunk step. 0 inside the deadband."""
    joint_on_stop: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    """Per joint C, B, A: its stop pushed on it during the last pymunk step, or its relative angle is
    within ``JOINT_STOP_TOLERANCE`` of +-joint_limit, shape (3,) bool."""
    cable_slack: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    """Per cable C, B, A: neither side of its deadband pulled during the last pymunk step (the whole
    cable carried no force, cable_tension exactly 0), shape (3,) bool. True after reset (no step yet)."""
    cable_at_slip: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    """Per cable C, B, A: it pulled with its slip force cable_max_tension (the cap F of the
    elasto-backlash law) during the last pymunk step, shape (3,) bool.

    A plant that models neither the cables nor the stops (a surrogate) reports False in all three."""


class ArmSim:
    """The physics plant. ``step(pulley_targets)`` advances one control step.

    Args:
        params: physical parameters (defaults from the paper's Table 1).
        joint_angles: initial relative joint angles in rad (default: home pose).
        pulley_angles: initial pulley angles in rad (default: those that hold the pose with the
            backlash taken up against gravity).
        joint_velocities: initial joint velocities in rad/s (default: rest).

    Besides the state, an ``ArmSim`` keeps the energy books: ``mechanical_energy()`` (kinetic,
    gravitational and the cables' elastic energy) and ``pulley_work``, the work the pulleys have
    done on the arm through the cables since reset. Every other element (the cable dampers, the
    joint friction, the hard stops) only takes energy out, so ``mechanical_energy()`` never exceeds
    its value at reset plus ``pulley_work`` (up to the integrator's error; tests/test_energy.py).
    """

    def __init__(
        self,
        params: ArmParams | None = None,
        joint_angles: np.ndarray | None = None,
        pulley_angles: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
    ) -> None:
        self.params = params or ArmParams()
        self.reset(joint_angles, pulley_angles, joint_velocities)

    # ------------------------------------------------------------------ public API
    def reset(
        self,
        joint_angles: np.ndarray | None = None,
        pulley_angles: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
    ) -> ArmState:
        """Rebuild the pymunk space at the given state (a rebuilt space replays bit for bit)."""
        p = self.params
        q = np.zeros(3) if joint_angles is None else _vec3(joint_angles, "joint_angles")
        if np.any(np.abs(q) > p.joint_limit + 1e-9):
            raise ValueError(f"joint_angles {q.tolist()} exceed the joint limit +-{p.joint_limit:.4f} rad")
        qd = np.zeros(3) if joint_velocities is None else _vec3(joint_velocities, "joint_velocities")
        u = holding_pulley_angles(q, p) if pulley_angles is None else _vec3(pulley_angles, "pulley_angles")
        u = np.clip(u, -p.pulley_range, p.pulley_range)
        self._build(q, qd)
        self._initial = {"joint_angles": q.copy(), "pulley_angles": u.copy(), "joint_velocities": qd.copy()}
        self._targets: list[np.ndarray] = []
        self.time = 0.0
        self._pulley = u.copy()
        self._pulley_vel = np.zeros(3)
        self._torque = [0.0, 0.0, 0.0]
        self._contacts = ((False, False, False), (False, False, False), (False, False, False))
        self.pulley_work = 0.0
        return self.state()

    def step(self, pulley_targets: np.ndarray) -> ArmState:
        """Move each pulley towards its target (clipped to the range, at most the rate limit) over
        one control step and integrate the arm. Returns the new state."""
        p = self.params
        target = _vec3(pulley_targets, "pulley_targets")
        self._targets.append(target)
        move = pulley_move(target, self._pulley, p)
        vel = move / p.control_dt
        rates = vel.tolist()
        r0, r1, r2 = rates
        a0, a1, a2 = self._pulley.tolist()
        n = self._steps
        h = p.control_dt / n
        space = self._space
        l0, l1, l2 = self._links
        work = 0.0
        for j in range(n):
            t = j * h  # the pulleys turn at a constant speed over the control step
            tau, cable = self._cable_torques([a0 + t * r0, a1 + t * r1, a2 + t * r2], rates, h)
            _SET_TORQUE(l0, tau[0])
            _SET_TORQUE(l1, tau[1])
            _SET_TORQUE(l2, tau[2])
            work += h * (cable[0] * r0 + cable[1] * r1 + cable[2] * r2)
            space.step(h)
            self._project(h)
        self._torque = cable
        self._contacts = self._last_regions()
        self.pulley_work += work
        self._pulley = self._pulley + move
        self._pulley_vel = vel
        self.time += p.control_dt
        state = self.state()
        if not all(map(math.isfinite, self._phi + self._omega)):
            raise FloatingPointError(f"the simulation diverged at t={self.time:.3f} s (state {state})")
        return state

    def state(self) -> ArmState:
        """The current state, as fresh arrays."""
        pa, pb, pc = self._phi
        wa, wb, wc = self._omega
        # tip of link A from its body (the body origin is the link centre)
        pos = self._links[2].position
        half = self.params.link_length / 2
        return ArmState(
            time=self.time,
            ee_pos=np.array([pos.x + half * math.cos(pc), pos.y + half * math.sin(pc)]),
            joint_angles=np.array([pa, pb - pa, pc - pb]),
            joint_velocities=np.array([wa, wb - wa, wc - wb]),
            link_angles=np.array([pa, pb, pc]),
            pulley_angles=self._pulley.copy(),
            pulley_velocities=self._pulley_vel.copy(),
            cable_tension=np.array(self._torque) / self.params.pulley_radius,
            joint_on_stop=np.array(self._contacts[2])
            | (np.abs([pa, pb - pa, pc - pb]) >= self.params.joint_limit - JOINT_STOP_TOLERANCE),
            cable_slack=~np.array(self._contacts[0]),
            cable_at_slip=np.array(self._contacts[1]),
        )

    def kinetic_energy(self) -> float:
        """Kinetic energy of the moving links and the payload, in J."""
        total = 0.0
        for b in self._links:
            total += 0.5 * b.mass * b.velocity.length_squared + 0.5 * b.moment * b.angular_velocity**2
        return total

    def potential_energy(self) -> float:
        """Gravitational energy of the links and the payload (zero at y = 0), in J."""
        g = self.params.gravity
        return sum(b.mass * g * b.local_to_world(b.center_of_gravity).y for b in self._links)

    def cable_energy(self) -> float:
        """Elastic energy stored in the three cables, in J (the integral of the spring force
        min(k e, F) over the penetration e)."""
        p = self.params
        k, cap, edge = p.cable_stiffness, p.cable_max_torque, p.backlash / 2
        total = 0.0
        for body, u in zip(self._links, self._pulley.tolist(), strict=True):
            e = abs(body.angle - u) - edge
            if e > 0:
                knee = cap / k
                total += 0.5 * k * e * e if e <= knee else cap * (e - knee) + 0.5 * cap * knee
        return total

    def mechanical_energy(self) -> float:
        """Kinetic + gravitational + cable elastic energy, in J."""
        return self.kinetic_energy() + self.potential_energy() + self.cable_energy()

    @property
    def space(self) -> pymunk.Space:
        """The pymunk space of the links, rebuilt on every reset. Stepping it directly leaves out
        the cables and the post-stabilisation: it is there for inspection and for timing pymunk
        alone (``benchmarks/env_speed.py``)."""
        return self._space

    def pivot_positions(self) -> np.ndarray:
        """World positions (m) of the pivots and the tip as carried by each body: shape (3, 2, 2),
        [link, (near end, far end), xy]: where the chain would show a gap (tests of chain integrity)."""
        half = self.params.link_length / 2
        out = np.empty((3, 2, 2))
        for i, b in enumerate(self._links):
            for j, x in enumerate((-half, half)):
                v = b.local_to_world((x, 0.0))
                out[i, j] = (v.x, v.y)
        return out

    # ------------------------------------------------------------------ cables
    def _cable_torques(self, u: list[float], udot: list[float], h: float) -> tuple[list[float], list[float]]:
        """The cable torques of the next pymunk step of length h, solved implicitly.

        pymunk first moves the bodies with their present speeds (phi1 = phi + h omega), then
        updates the speeds with the forces at phi1. So the spring acts on the penetration at phi1
        and the damper on the change of the penetration over the next step, which depends on the
        new link speeds omega': the momentum balance of the chain in its absolute link angles,

            M(phi1) (omega' - omega) = h (Q(phi1, omega) + tau(omega')),

        with Q gravity, the centripetal terms and the joint friction, is solved for omega' by
        Newton's method (tau_i depends on omega'_i alone, piecewise linearly and monotonically, so
        the solution is unique). The damper's implicit treatment is what keeps a stiff, heavily
        damped cable stable at a step far longer than its microsecond inertial mode: the link then
        moves with its pulley, as the damper makes it.
        """
        phi, w = self._phi, self._omega
        k0, k1, k2, k01, k02, k12 = self._metric
        c01, c02, c12 = math.cos(phi[0] - phi[1]), math.cos(phi[0] - phi[2]), math.cos(phi[1] - phi[2])
        s01, s02, s12 = math.sin(phi[0] - phi[1]), math.sin(phi[0] - phi[2]), math.sin(phi[1] - phi[2])
        m01, m02, m12 = k01 * c01, k02 * c02, k12 * c12
        w0, w1, w2 = w
        g = self._gravity_lever
        beta, k, c, cap, edge, lim, stop = self._law
        q0, q1, q2 = w0, w1 - w0, w2 - w1
        # generalised forces on the absolute angles: gravity, centripetal, joint friction
        f0 = -g[0] * math.cos(phi[0]) - k01 * s01 * w1 * w1 - k02 * s02 * w2 * w2 - beta * (q0 - q1)
        f1 = -g[1] * math.cos(phi[1]) + k01 * s01 * w0 * w0 - k12 * s12 * w2 * w2 - beta * (q1 - q2)
        f2 = -g[2] * math.cos(phi[2]) + k02 * s02 * w0 * w0 + k12 * s12 * w1 * w1 - beta * q2
        b0 = k0 * w0 + m01 * w1 + m02 * w2 + h * f0
        b1 = m01 * w0 + k1 * w1 + m12 * w2 + h * f1
        b2 = m02 * w0 + m12 * w1 + k2 * w2 + h * f2

        # The elements, each a unilateral law on a speed g . omega': both sides of each cable's
        # deadband and of each joint's stops. A side that cannot engage within the step (its
        # edge farther than the link could travel) is left out.
        elements, owners = [], []  # owner: the cable (0-2) or the joint stop (3-5) of each element
        reach = h * (abs(w0) + abs(w1) + abs(w2) + _REACH_SPEED)
        x = list(w)  # Newton starts from the present speeds, the solution of the last step
        for i in range(3):
            d = phi[i] - u[i]
            for s in (1.0, -1.0):
                e1 = s * d - edge
                if e1 < -reach - h * abs(udot[i]):
                    continue
                e1p = e1 if e1 > 0.0 else 0.0
                spring = k * e1p if k * e1p < cap else cap
                g = _UNIT[i]
                elements.append((g, s, s * udot[i], e1, spring - c * e1p / h, c, cap, _UNIT_JAC[i]))
                owners.append(i)
        n_cable = len(elements)
        for j in range(3):
            q = phi[j] - (phi[j - 1] if j else 0.0)
            for s in (1.0, -1.0):
                e1 = s * q - lim
                if e1 < -reach:
                    continue
                # a hard stop: no further penetration, none undone (the projection does that)
                elements.append(
                    (
                        _JOINT[j],
                        s,
                        0.0,
                        e1,
                        -stop * (e1 if e1 > 0.0 else 0.0) / h,
                        stop,
                        math.inf,
                        _JOINT_JAC[j],
                    )
                )
                owners.append(3 + j)
        mass = (k0, m01, m02, m01, k1, m12, m02, m12, k2)
        tau, jac, regions, cable = _element_forces(x, elements, h, n_cable)
        scale = 1e-12 * (abs(b0) + abs(b1) + abs(b2) + h * (abs(tau[0]) + abs(tau[1]) + abs(tau[2])) + 1e-300)
        full, seen = True, [regions]
        for n in range(_NEWTON_ITERATIONS):
            x0, x1, x2 = x
            r0 = k0 * x0 + m01 * x1 + m02 * x2 - b0 - h * tau[0]
            r1 = m01 * x0 + k1 * x1 + m12 * x2 - b1 - h * tau[1]
            r2 = m02 * x0 + m12 * x1 + k2 * x2 - b2 - h * tau[2]
            if abs(r0) + abs(r1) + abs(r2) <= scale:
                break
            # Newton direction, exact within the present regions of the piecewise-linear laws
            j = jac
            d = _solve3(
                [
                    [k0 + h * j[0], m01 + h * j[1], m02 + h * j[2]],
                    [m01 + h * j[3], k1 + h * j[4], m12 + h * j[5]],
                    [m02 + h * j[6], m12 + h * j[7], k2 + h * j[8]],
                ],
                [-r0, -r1, -r2],
            )
            if full:
                # a full step first: where it lands in the regions it was computed in, it is exact
                x = [x0 + d[0], x1 + d[1], x2 + d[2]]
                tau, jac, landed, cable = _element_forces(x, elements, h, n_cable)
                if landed == regions:
                    break
                # back in regions already seen: the steps would cycle, the line search cannot
                full = landed not in seen and n + 1 < _FULL_STEPS
                seen.append(landed)
                regions = landed
            else:  # regions keep changing: the exact line search cannot cycle
                x = _line_search(x, d, [r0, r1, r2], mass, tau, elements, h)
                tau, jac, regions, cable = _element_forces(x, elements, h, n_cable)
        # the regions of the solution (every branch above leaves those of the final x)
        self._regions = (regions, owners)
        return tau, cable

    def _last_regions(self) -> tuple[tuple[bool, ...], tuple[bool, ...], tuple[bool, ...]]:
        """From the regions of the last cable solve: which cables pulled, which pulled with the
        cap F (region 3, the only way a force reaches F: see ``_pull``) and which stops pushed."""
        regions, owners = self._regions
        pulled, slipped, pushed = [False] * 3, [False] * 3, [False] * 3
        n = len(owners)
        for m, owner in enumerate(owners):
            region = (regions >> (2 * (n - 1 - m))) & 3  # _element_forces packs the first element highest
            if not region:
                continue
            if owner < 3:
                pulled[owner] = True
                slipped[owner] = slipped[owner] or region == 3
            else:
                pushed[owner - 3] = True
        return tuple(pulled), tuple(slipped), tuple(pushed)

    # ------------------------------------------------------------------ post-stabilisation
    def _project(self, h: float) -> None:
        """Position-level correction after each pymunk step of length h (post-stabilisation).

        The constraints in the pymunk space act on velocities only (their bias, which would turn a
        position error into a velocity and so into kinetic energy, is capped at ``_MAX_BIAS``). The
        positions follow here instead, without adding energy:

        * the link rates are the projection of pymunk's body velocities onto the chain that is
          orthogonal in the mass metric (``_chain_rates``), which completes pymunk's pivot solve;
        * the link angles advance with those new rates (phi' = phi + h omega'): the position update
          that makes the cable law's energy books close (docs/physics.md);
        * a relative angle past +-joint_limit is put back on the limit (the stops in the cable solve
          keep it there; this only removes rounding);
        * every body is put where its angle says along the chain (the pivots coincide) and given the
          velocity its link rates imply.
        """
        p = self.params
        lim = p.joint_limit
        half = p.link_length / 2
        length = p.link_length
        links = self._links
        omega = self._chain_rates([links[0].angle, links[1].angle, links[2].angle])
        start = self._phi
        prev_phi = 0.0
        px, py = length, 0.0
        vx, vy = 0.0, 0.0
        phis = []
        reach = self._cog_reach
        for i in range(3):
            body = links[i]
            phi = start[i] + h * omega[i]
            q = phi - prev_phi
            if q > lim or q < -lim:
                phi = prev_phi + (lim if q > 0 else -lim)
            prev_phi = phi
            phis.append(phi)
            w = omega[i]
            r = reach[i]
            c, s = math.cos(phi), math.sin(phi)
            _SET_ANGLE(body, phi)
            _SET_POSITION(body, (px + half * c, py + half * s))
            _SET_VELOCITY(body, (vx - w * r * s, vy + w * r * c))
            _SET_SPIN(body, w)
            px, py = px + length * c, py + length * s
            vx, vy = vx - w * length * s, vy + w * length * c
        self._phi = phis
        self._omega = omega

    # pymunk does not pickle its solver's warm-start impulses, so a pickled space would not step
    # like the original; a pickle holds the episode's start and pulley targets and replays them.
    def __getstate__(self) -> dict:
        return {"params": self.params, "initial": self._initial, "targets": self._targets}

    def __setstate__(self, state: dict) -> None:
        self.params = state["params"]
        self.reset(**state["initial"])
        for target in state["targets"]:
            self.step(target)

    def _chain_rates(self, phi: list[float]) -> list[float]:
        """Absolute link rates from the bodies' velocities: the projection onto the chain that is
        orthogonal in the mass metric, so it never adds kinetic energy (pymunk's velocities carry a
        small pivot residual). Solves the 3x3 normal equations (J^T M J) w = J^T M v, written out
        for the three links: body i's velocity is sum_{j<i} L w_j n_j + r_i w_i n_i."""
        k = self._metric
        a, b, c = self._links
        p0, p1, p2 = phi
        c01, c02, c12 = math.cos(p0 - p1), math.cos(p0 - p2), math.cos(p1 - p2)
        n0 = (-math.sin(p0), math.cos(p0))
        n1 = (-math.sin(p1), math.cos(p1))
        n2 = (-math.sin(p2), math.cos(p2))
        va, vb, vc = a.velocity, b.velocity, c.velocity
        # J^T M v: each body's momentum projected on the directions its velocity depends on
        ma, mb, mc = self._masses
        la, lb, lc = ma * va.x, mb * vb.x, mc * vc.x
        ya, yb, yc = ma * va.y, mb * vb.y, mc * vc.y
        r0, r1, r2 = self._cog_reach
        length = self.params.link_length
        i0, i1, i2 = self._moments
        rhs0 = (
            r0 * (n0[0] * la + n0[1] * ya) + length * (n0[0] * (lb + lc) + n0[1] * (yb + yc)) + i0 * a.angular_velocity
        )
        rhs1 = r1 * (n1[0] * lb + n1[1] * yb) + length * (n1[0] * lc + n1[1] * yc) + i1 * b.angular_velocity
        rhs2 = r2 * (n2[0] * lc + n2[1] * yc) + i2 * c.angular_velocity
        m01, m02, m12 = k[3] * c01, k[4] * c02, k[5] * c12
        return _solve3([[k[0], m01, m02], [m01, k[1], m12], [m02, m12, k[2]]], [rhs0, rhs1, rhs2])

    # ------------------------------------------------------------------ construction
    def _build(self, q: np.ndarray, qd: np.ndarray) -> None:
        p = self.params
        self._steps = p.pymunk_steps  # raises ValueError for a cable the numerics cannot hold
        space = pymunk.Space()
        space.gravity = (0.0, -p.gravity)
        space.iterations = p.solver_iterations
        length, half = p.link_length, p.link_length / 2
        phi = absolute_angles(q)
        omega = absolute_angles(qd)

        links: list[pymunk.Body] = []
        hard: list[pymunk.Constraint] = []
        soft: list[pymunk.Constraint] = []
        prev = space.static_body  # link D, along +x from the origin
        prev_anchor = (length, 0.0)
        pivot = np.array([length, 0.0])
        pivot_vel = np.zeros(2)
        for i in range(3):
            mass, moment, cog = p.link_mass, p.link_moment, (0.0, 0.0)
            if i == 2 and p.payload_mass > 0:
                # point payload at the tip of link A: one rigid body with the link, its centre of
                # gravity shifted towards the tip and its moment about that centre
                mass = p.link_mass + p.payload_mass
                xc = p.payload_mass * half / mass
                moment = p.link_moment + p.link_mass * xc**2 + p.payload_mass * (half - xc) ** 2
                cog = (xc, 0.0)
            body = pymunk.Body(mass, moment)
            body.center_of_gravity = cog
            direction = np.array([math.cos(phi[i]), math.sin(phi[i])])
            normal = np.array([-direction[1], direction[0]])
            centre = pivot + half * direction
            # the angle first: pymunk keeps the centre of gravity where it is when the angle is
            # set, so with a payload's offset centre of gravity the other order moves the link
            body.angle = float(phi[i])
            body.position = (float(centre[0]), float(centre[1]))
            # velocity of the body origin (link centre) from the pivot's velocity and the spin
            centre_vel = pivot_vel + omega[i] * half * normal
            cog_world = np.array(body.local_to_world(cog)) - centre
            cog_vel = centre_vel + omega[i] * np.array([-cog_world[1], cog_world[0]])
            body.velocity = (float(cog_vel[0]), float(cog_vel[1]))
            body.angular_velocity = float(omega[i])
            space.add(body)

            joint = pymunk.PivotJoint(prev, body, prev_anchor, (-half, 0.0))
            joint.max_bias = _MAX_BIAS
            joint.collide_bodies = False
            hard.append(joint)
            if p.joint_damping > 0:
                soft.append(pymunk.DampedRotarySpring(prev, body, 0.0, 0.0, p.joint_damping))

            links.append(body)
            prev, prev_anchor = body, (half, 0.0)
            pivot = pivot + length * direction
            pivot_vel = pivot_vel + omega[i] * length * normal

        # pymunk solves constraints in the order added: the stops and pivots get the last word
        space.add(*soft, *hard)
        self._space = space
        self._cog_reach = [half + b.center_of_gravity.x for b in links]
        self._masses = [b.mass for b in links]
        self._moments = [b.moment for b in links]
        self._metric = _chain_metric(self._masses, self._cog_reach, self._moments, length)
        # a stop's damper, so large against the chain's inertia that the stop is rigid
        stop = 1e6 * self._metric[0] / p.sim_dt
        self._law = (
            p.joint_damping,
            p.cable_stiffness,
            p.cable_damping,
            p.cable_max_torque,
            p.backlash / 2,
            p.joint_limit,
            stop,
        )
        self._phi = [float(a) for a in phi]
        self._omega = [float(w) for w in omega]
        m0, m1, m2 = self._masses
        r0, r1, r2 = self._cog_reach
        # gravity torque on phi_i is -g * lever_i * cos(phi_i): the mass it carries times its reach
        self._gravity_lever = [
            p.gravity * (m0 * r0 + (m1 + m2) * length),
            p.gravity * (m1 * r1 + m2 * length),
            p.gravity * m2 * r2,
        ]
        self._links = links


def _pull(e2: float, alpha: float, c: float, cap: float, h: float) -> tuple[float, int]:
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


def _element_forces(
    x: list[float], elements: list, h: float, n_cable: int = 0
) -> tuple[list[float], list[float], int, list[float]]:
    """Generalised torques of the elements on the absolute angles for link speeds x, the
    derivative of minus those torques with respect to x (3x3, row-major, symmetric), and the
    regions the elements are in (an int, two bits each), which tell whether a Newton step stayed
    in the piecewise-linear pieces it was computed in.

    Each element is a deadband side of a cable or a joint stop, acting on the speed v = g . x. Its
    penetration beyond the edge goes from e1 to e2 = e1 + h s (v - v_edge) over the step; the
    spring acts on e1, the damper on the change of the positive part of the penetration:
    f = clip(min(k e1+, F) + c (e2+ - e1+) / h, 0, F) = clip(alpha + c e2+ / h, 0, F). This is
    continuous in every parameter and in v, and it stops a link that reaches the edge within a step
    right there (the inelastic limit) when c h dwarfs its inertia; a joint stop is the same law
    with no spring, no cap and a damper that makes it rigid. The last value returned is the
    torques of the first ``n_cable`` elements alone (the cables)."""
    x0, x1, x2 = x
    t0 = t1 = t2 = 0.0
    jac = [0.0] * 9
    regions = 0
    cable = None
    for n, ((g0, g1, g2), s, v_edge, e1, alpha, c, cap, pattern) in enumerate(elements):
        if n == n_cable:
            cable = [t0, t1, t2]
        regions <<= 2
        f, region = _pull(e1 + h * (s * (g0 * x0 + g1 * x1 + g2 * x2) - v_edge), alpha, c, cap, h)
        if not region:
            continue
        regions |= region
        if region == 1:
            for m, w in pattern:
                jac[m] += c * w
        sf = s * f
        t0 -= sf * g0
        t1 -= sf * g1
        t2 -= sf * g2
    tau = [t0, t1, t2]
    return tau, jac, regions, tau if cable is None else cable


def _line_search(
    x: list[float], d: list[float], r: list[float], mass: tuple, tau: list[float], elements: list, h: float
) -> list[float]:
    """x + t d with t minimising, along d, the convex function whose gradient is the residual
    M x - b - h tau(x) (each element's force rises with the speed it acts on, so the residual is
    monotone): its derivative along d is piecewise linear in t, with kinks where an element
    changes region, so the minimum is found exactly by walking the kinks. A full Newton step
    (t = 1) when no region changes on the way."""
    md = [mass[3 * i] * d[0] + mass[3 * i + 1] * d[1] + mass[3 * i + 2] * d[2] for i in range(3)]
    curvature = d[0] * md[0] + d[1] * md[1] + d[2] * md[2]
    g0 = d[0] * r[0] + d[1] * r[1] + d[2] * r[2] + h * (d[0] * tau[0] + d[1] * tau[1] + d[2] * tau[2])
    # along the line each element sees the speed gx + t gd; its pull projected on d is -s f gd
    lines, kinks = [], []
    for g, s, v_edge, e1, alpha, c, cap, _ in elements:
        gd = g[0] * d[0] + g[1] * d[1] + g[2] * d[2]
        if gd == 0.0:
            continue
        gx = g[0] * x[0] + g[1] * x[1] + g[2] * x[2]
        lines.append((gx, gd, s, v_edge, e1, alpha, c, cap))
        # speeds where e2 = 0, where the force leaves 0 and where it reaches the cap
        for e2 in (0.0, -alpha * h / c, (cap - alpha) * h / c):
            if 0.0 <= e2 < math.inf:
                t = (((e2 - e1) / h + v_edge) * s - gx) / gd
                if t > 0.0:
                    kinks.append(t)
    kinks.sort()

    def slope_along(t: float) -> tuple[float, float]:
        """The derivative along d at t, and its rate of change past t."""
        pull, rate = 0.0, 0.0
        for gx, gd, s, v_edge, e1, alpha, c, cap in lines:
            f, region = _pull(e1 + h * (s * (gx + t * gd) - v_edge), alpha, c, cap, h)
            if region == 1:
                rate += c * gd * gd
            pull += s * f * gd
        return g0 + t * curvature + h * pull, curvature + h * rate

    t_prev, g_prev = 0.0, slope_along(0.0)[0]
    for t in kinks:
        g, _ = slope_along(t)
        if g >= 0.0:
            t_star = t_prev + (t - t_prev) * (-g_prev) / (g - g_prev) if g > g_prev else t
            return [x[0] + t_star * d[0], x[1] + t_star * d[1], x[2] + t_star * d[2]]
        t_prev, g_prev = t, g
    # past the last kink the derivative is linear in t
    _, rate = slope_along(t_prev + 1.0)
    t_star = t_prev - g_prev / rate
    return [x[0] + t_star * d[0], x[1] + t_star * d[1], x[2] + t_star * d[2]]


def _chain_metric(
    masses: list[float], reach: list[float], moments: list[float], length: float
) -> tuple[float, float, float, float, float, float]:
    """The constant parts of the chain's mass matrix in absolute link angles: M_ii and the
    coefficients K_ij of M_ij = K_ij cos(phi_i - phi_j), as (M_00, M_11, M_22, K_01, K_02, K_12)."""
    m0, m1, m2 = masses
    r0, r1, r2 = reach
    i0, i1, i2 = moments
    return (
        m0 * r0**2 + (m1 + m2) * length**2 + i0,
        m1 * r1**2 + m2 * length**2 + i1,
        m2 * r2**2 + i2,
        (m1 * r1 + m2 * length) * length,
        m2 * r2 * length,
        m2 * r2 * length,
    )


def _solve3(a: list[list[float]], b: list[float]) -> list[float]:
    """Cramer's rule for a 3x3 system (the mass matrix here is symmetric positive definite)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c0 = a11 * a22 - a12 * a21
    c1 = a10 * a22 - a12 * a20
    c2 = a10 * a21 - a11 * a20
    det = a00 * c0 - a01 * c1 + a02 * c2
    x0 = (b[0] * c0 - a01 * (b[1] * a22 - a12 * b[2]) + a02 * (b[1] * a21 - a11 * b[2])) / det
    x1 = (a00 * (b[1] * a22 - a12 * b[2]) - b[0] * c1 + a02 * (a10 * b[2] - b[1] * a20)) / det
    x2 = (a00 * (a11 * b[2] - b[1] * a21) - a01 * (a10 * b[2] - b[1] * a20) + b[0] * c2) / det
    return [x0, x1, x2]


def _vec3(x: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr.copy()
