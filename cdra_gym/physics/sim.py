"""The CDRA plant: a pymunk world with constrained links and elasto-backlash cables.

Design (explained at length in docs/physics.md):

* Links C, B, A are dynamic pymunk bodies hinged by ``PivotJoint``s whose error is corrected in a
  single step, with ``RotaryLimitJoint`` stops at +-joint_limit and a ``DampedRotarySpring`` of zero
  stiffness for the joint friction.
* Each pulley is a kinematic body (a position servo that moves at most pulley_rate_limit per
  control step). Cable i is a ``RotaryLimitJoint`` between pulley i and link i: no torque while the
  link's absolute angle is within backlash/2 of the pulley angle, and beyond it a constraint whose
  error relaxes with the time constant cable_damping / cable_stiffness. That is the elasto-backlash
  law in its overdamped limit (the paper's cable has a damping ratio of about 20, so its inertial mode
  lasts microseconds), solved implicitly, which keeps the chain whole where an explicit 1e5 N m/rad
  spring tears pymunk's pivots apart.
* A cable transmits at most cable_max_tension; beyond it the cable slips, so a pulley pulling a
  link into its joint stop can never overpower the stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from cdra_gym.physics.kinematics import (
    absolute_angles,
    forward_kinematics,
    holding_pulley_angles,
    pulley_positions,
)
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
# Depth (rad) at which a corrected contact is left inside its limit, so pymunk keeps it active.
_CONTACT = 1e-9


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
    (positive turns the link counter-clockwise). 0 inside the deadband."""


class ArmSim:
    """The physics plant. ``step(pulley_targets)`` advances one control step.

    Args:
        params: physical parameters (defaults from the paper's Table 1).
        joint_angles: initial relative joint angles in rad (default: home pose).
        pulley_angles: initial pulley angles in rad (default: those that hold the pose with the
            backlash taken up against gravity).
        joint_velocities: initial joint velocities in rad/s (default: rest).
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
        self._build(q, qd, u)
        self._initial = {"joint_angles": q.copy(), "pulley_angles": u.copy(), "joint_velocities": qd.copy()}
        self._targets: list[np.ndarray] = []
        self.time = 0.0
        self._pulley = u.copy()
        self._pulley_vel = np.zeros(3)
        return self.state()

    def step(self, pulley_targets: np.ndarray) -> ArmState:
        """Move each pulley towards its target (clipped to the range, at most the rate limit) over
        one control step and integrate the arm. Returns the new state."""
        p = self.params
        target = np.clip(_vec3(pulley_targets, "pulley_targets"), -p.pulley_range, p.pulley_range)
        self._targets.append(target)
        move = np.clip(target - self._pulley, -p.pulley_rate_limit, p.pulley_rate_limit)
        vel = move / p.control_dt
        for body, w in zip(self._pulleys, vel.tolist(), strict=True):
            _SET_SPIN(body, w)
        dt = p.sim_dt
        space = self._space
        for _ in range(p.substeps):
            space.step(dt)
            self._project()
        new = self._pulley + move
        for body, a in zip(self._pulleys, new.tolist(), strict=True):
            _SET_ANGLE(body, a)  # remove float drift of the kinematic integration
        self._pulley = new
        self._pulley_vel = vel
        self.time += p.control_dt
        state = self.state()
        if not (np.all(np.isfinite(state.ee_pos)) and np.all(np.isfinite(state.joint_velocities))):
            raise FloatingPointError(f"the simulation diverged at t={self.time:.3f} s (state {state})")
        return state

    def state(self) -> ArmState:
        """The current state, as fresh arrays."""
        p = self.params
        a, b, c = self._links
        pa, pb, pc = a.angle, b.angle, c.angle
        wa, wb, wc = a.angular_velocity, b.angular_velocity, c.angular_velocity
        # tip of link A from its body (the body origin is the link centre)
        pos = c.position
        half = p.link_length / 2
        return ArmState(
            time=self.time,
            ee_pos=np.array([pos.x + half * math.cos(pc), pos.y + half * math.sin(pc)]),
            joint_angles=np.array([pa, pb - pa, pc - pb]),
            joint_velocities=np.array([wa, wb - wa, wc - wb]),
            link_angles=np.array([pa, pb, pc]),
            pulley_angles=self._pulley.copy(),
            pulley_velocities=self._pulley_vel.copy(),
            cable_tension=self._tension((pa, pb, pc)),
        )

    def cable_tension(self) -> np.ndarray:
        """Signed cable tensions, in N, over the last pymunk step."""
        return self._tension(tuple(b.angle for b in self._links))

    def _tension(self, phi: tuple[float, float, float]) -> np.ndarray:
        scale = 1.0 / (self.params.sim_dt * self.params.pulley_radius)
        out = []
        for cable, angle, pulley in zip(self._cables, phi, self._pulley.tolist(), strict=True):
            # pymunk reports the magnitude; the cable pushes its link back towards the pulley
            j = cable.impulse * scale
            out.append(-j if angle > pulley else j)
        return np.array(out)

    def kinetic_energy(self) -> float:
        """Kinetic energy of the moving links, in J."""
        total = 0.0
        for b in self._links:
            total += 0.5 * b.mass * b.velocity.length_squared + 0.5 * b.moment * b.angular_velocity**2
        return total

    def pivot_positions(self) -> np.ndarray:
        """World positions (m) of the pivots and the tip as carried by each body: shape (3, 2, 2),
        [link, (near end, far end), xy]. Used by tests of chain integrity and by the renderer."""
        half = self.params.link_length / 2
        out = np.empty((3, 2, 2))
        for i, b in enumerate(self._links):
            for j, x in enumerate((-half, half)):
                v = b.local_to_world((x, 0.0))
                out[i, j] = (v.x, v.y)
        return out

    def fk_error(self) -> float:
        """Distance (m) between the simulated end effector and the forward kinematics of the
        simulated joint angles: zero for a chain that holds together."""
        s = self.state()
        return float(np.linalg.norm(s.ee_pos - forward_kinematics(s.joint_angles, self.params)))

    # ------------------------------------------------------------------ post-stabilisation
    def _project(self) -> None:
        """Position-level correction after each pymunk step (post-stabilisation).

        The constraints in the pymunk space act on velocities only (their bias, which would turn a
        position error into a velocity and so into kinetic energy, is capped at ``_MAX_BIAS``). Their
        position errors are removed here instead, without touching velocities:

        * cable i: a link past the edge of its deadband by e relaxes towards the static deflection
          tau / cable_stiffness (tau the cable torque) with the cable's time constant
          cable_damping / cable_stiffness: e <- e_s + (e - e_s) exp(-dt / time constant);
        * joint stops are hard: a relative angle past +-joint_limit is put back on the limit;
        * every body is put where its angle says along the chain (the pivots coincide) and given the
          velocity its joint rates imply.

        Each corrected contact is left ``_CONTACT`` rad inside its constraint, so that pymunk keeps
        it active next step and resting contacts carry their load. ``last_projection`` keeps the
        largest pivot residual (m) and stop overshoot (rad) it removed, for diagnostics.
        """
        p = self.params
        lim = p.joint_limit
        edge = p.backlash / 2
        half = p.link_length / 2
        length = p.link_length
        decay = self._cable_decay
        inv_k_dt = 1.0 / (p.cable_stiffness * p.sim_dt)
        links = self._links
        phis = [b.angle for b in links]
        omega = self._chain_rates(phis)
        prev_phi = 0.0
        overshoot = 0.0
        px, py = length, 0.0
        vx, vy = 0.0, 0.0
        drift = 0.0
        for i in range(3):
            body = links[i]
            phi = phis[i]
            # cable: elastic relaxation of the deflection beyond the deadband edge
            u = self._pulleys[i].angle
            d = phi - u
            if d > edge or d < -edge:
                sign = 1.0 if d > 0 else -1.0
                static = self._cables[i].impulse * inv_k_dt
                e = static + (sign * d - edge - static) * decay
                phi = u + sign * (edge + (e if e > _CONTACT else _CONTACT))
            # joint stop: hard (pymunk makes the contact inelastic)
            q = phi - prev_phi
            if q > lim or q < -lim:
                overshoot = max(overshoot, abs(q) - lim)
                phi = prev_phi + (lim + _CONTACT if q > 0 else -lim - _CONTACT)
            prev_phi = phi
            # put the body where its angle says along the chain, with the velocity the rates imply
            w = omega[i]
            reach = self._cog_reach[i]
            c, s = math.cos(phi), math.sin(phi)
            cx, cy = px + half * c, py + half * s
            old = body.position
            drift = max(drift, math.hypot(old.x - cx, old.y - cy))
            _SET_ANGLE(body, phi)
            _SET_POSITION(body, (cx, cy))
            _SET_VELOCITY(body, (vx - w * reach * s, vy + w * reach * c))
            _SET_SPIN(body, w)
            px, py = px + length * c, py + length * s
            vx, vy = vx - w * length * s, vy + w * length * c
        self.last_projection = (drift, overshoot)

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
    def _build(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> None:
        p = self.params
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
                # point payload at the tip of link A: shift the centre of gravity towards it
                mass = p.link_mass + p.payload_mass
                xc = p.payload_mass * half / mass
                moment = p.link_moment + p.link_mass * xc**2 + p.payload_mass * (half - xc) ** 2
                cog = (xc, 0.0)
            body = pymunk.Body(mass, moment)
            body.center_of_gravity = cog
            direction = np.array([math.cos(phi[i]), math.sin(phi[i])])
            normal = np.array([-direction[1], direction[0]])
            centre = pivot + half * direction
            body.position = (float(centre[0]), float(centre[1]))
            body.angle = float(phi[i])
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
            stop = pymunk.RotaryLimitJoint(prev, body, -p.joint_limit, p.joint_limit)
            stop.max_bias = _MAX_BIAS
            hard.extend([stop, joint])
            if p.joint_damping > 0:
                soft.append(pymunk.DampedRotarySpring(prev, body, 0.0, 0.0, p.joint_damping))

            links.append(body)
            prev, prev_anchor = body, (half, 0.0)
            pivot = pivot + length * direction
            pivot_vel = pivot_vel + omega[i] * length * normal

        pulleys: list[pymunk.Body] = []
        cables: list[pymunk.Constraint] = []
        for i, where in enumerate(pulley_positions(p)):
            pulley = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            pulley.position = (float(where[0]), float(where[1]))
            pulley.angle = float(u[i])
            space.add(pulley)
            if p.backlash > 0:
                cable: pymunk.Constraint = pymunk.RotaryLimitJoint(pulley, links[i], -p.backlash / 2, p.backlash / 2)
            else:
                cable = pymunk.GearJoint(pulley, links[i], 0.0, 1.0)
            cable.max_bias = _MAX_BIAS
            cable.max_force = p.cable_max_torque
            soft.append(cable)
            pulleys.append(pulley)
            cables.append(cable)

        # pymunk solves constraints in the order added: the stops and pivots get the last word
        space.add(*soft, *hard)
        self._space = space
        self._cog_reach = [half + b.center_of_gravity.x for b in links]
        self._masses = [b.mass for b in links]
        self._moments = [b.moment for b in links]
        # the constant parts of the chain's mass matrix in absolute link rates (see _chain_rates)
        m0, m1, m2 = self._masses
        r0, r1, r2 = self._cog_reach
        i0, i1, i2 = self._moments
        self._metric = (
            m0 * r0**2 + (m1 + m2) * length**2 + i0,
            m1 * r1**2 + m2 * length**2 + i1,
            m2 * r2**2 + i2,
            (m1 * r1 + m2 * length) * length,
            m2 * r2 * length,
            m2 * r2 * length,
        )
        self._cable_decay = math.exp(-p.sim_dt / p.cable_time_constant)
        self.last_projection = (0.0, 0.0)
        self._links = links
        self._pulleys = pulleys
        self._cables = cables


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
