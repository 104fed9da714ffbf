"""The CDRA plant: a pymunk world with constrained links and elasto-backlash cables.

Design (explained at length in docs/physics.md):

* Links C, B, A are dynamic pymunk bodies hinged by ``PivotJoint``s, with a
  ``DampedRotarySpring`` of zero stiffness for the joint friction; the stops at +-joint_limit are
  unilateral elements of the cable solve. Position errors of the pivots are removed after each
  pymunk step (post-stabilisation, ``kernels._project``), never turned into velocity.
* Each pulley is a position servo: it moves at most pulley_rate_limit per control step, at a
  constant speed within the step.
* Cable i is a spring-damper with a deadband (the elasto-backlash law of docs/physics.md) between
  pulley i and the absolute angle of link i, applied to link i as a torque. The torque of each
  pymunk step is solved for implicitly in the damper (``kernels._cable_torques``: the damper acts on
  the link speed at the end of the step, through the chain's mass matrix), and the spring acts on
  the positions pymunk integrates to, so stiff, heavily damped cables (the paper's) are stable at
  the 2.5 ms default step while soft ones ring. ``ArmParams.pymunk_steps`` picks the number of
  pymunk steps per control step from the stiffness, damping and the chain's inertia.

pymunk builds the bodies and pivots and steps them; the loop over the pymunk steps of a control
step (the cable solve, pymunk's step, the projection) is compiled (``cdra_gym.physics.kernels``), one
call for every arm of a batch (``cdra_gym.physics.ArmBatch``; an ``ArmSim`` is a batch of one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymunk

from cdra_gym.physics import _chipmunk, kernels
from cdra_gym.physics.chain import ArmBodies, Chain
from cdra_gym.physics.kernels import (
    C_BETA,
    C_C,
    C_CAP,
    C_DT,
    C_EDGE,
    C_HALF,
    C_K,
    C_LENGTH,
    C_LEVER,
    C_LIM,
    C_MASS,
    C_METRIC,
    C_MOMENT,
    C_RANGE,
    C_RATE,
    C_REACH,
    C_STEPS,
    C_STOP,
    N_CONSTS,
    N_STATE,
    S_CABLE,
    S_DIVERGED,
    S_EE,
    S_OMEGA,
    S_PHI,
    S_PULLED,
    S_PULLEY,
    S_PULLEY_VEL,
    S_PUSHED,
    S_SLIPPED,
    S_TIME,
    S_WORK,
)
from cdra_gym.physics.kinematics import absolute_angles, holding_pulley_angles
from cdra_gym.physics.params import ArmParams

# Largest correction speed (rad/s, m/s) a constraint may add: position errors are fixed in the
# post-stabilisation instead, so that no constraint turns an error into kinetic energy.
_MAX_BIAS = 1e-9
# A joint within this (rad) of +-joint_limit is on its stop (the projection puts a joint that
# overshoots exactly on the limit; this only absorbs the rounding of phi_j - phi_{j-1}).
JOINT_STOP_TOLERANCE = 1e-9
_chipmunk.self_test()  # ImportError, naming what changed, if a pymunk release moved its internals
FUNCTIONS = _chipmunk.function_table()
"""The Chipmunk functions' addresses, as every compiled step takes them."""
_ONE = np.ones(1, dtype=np.bool_)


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
        self._bind(np.zeros((1, 4), dtype=np.int64), np.zeros((1, N_CONSTS)), np.zeros((1, N_STATE)))
        self.reset(joint_angles, pulley_angles, joint_velocities)

    @classmethod
    def in_rows(
        cls,
        rows: tuple[np.ndarray, np.ndarray, np.ndarray],
        params: ArmParams | None = None,
        joint_angles: np.ndarray | None = None,
        pulley_angles: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
        pool: SpacePool | None = None,
    ) -> ArmSim:
        """An ArmSim whose rows (addresses, constants, state: (1, n) arrays, ``kernels``'s layout)
        are the given ones, views of a batch's arrays, so that one compiled call steps the batch;
        with a ``pool``, its bodies live in a pymunk space it shares with other arms (stepped only
        by the batch's grouped step, ``kernels.step_grouped``)."""
        sim = cls.__new__(cls)
        sim.params = params or ArmParams()
        sim._pool = pool
        sim._bind(*rows)
        sim.reset(joint_angles, pulley_angles, joint_velocities)
        return sim

    def _bind(self, ptrs: np.ndarray, consts: np.ndarray, state: np.ndarray) -> None:
        """Keep the arm's rows in these (1, n) arrays: its own, or views of a batch's
        (``cdra_gym.physics.ArmBatch``), which the kernels step all at once."""
        self._ptrs, self._consts, self._st = ptrs, consts, state

    def _check_finite(self) -> None:
        if self._st[0, S_DIVERGED]:
            raise FloatingPointError(f"the simulation diverged at t={self.time:.3f} s (state {self.state()})")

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
        return self.state()

    def step(self, pulley_targets: np.ndarray) -> ArmState:
        """Move each pulley towards its target (clipped to the range, at most the rate limit) over
        one control step and integrate the arm (``cdra_gym.physics.kernels``). Returns the new state."""
        target = _vec3(pulley_targets, "pulley_targets")
        self._targets.append(target)
        kernels.step_arms(FUNCTIONS, self._ptrs, self._consts, self._st, target[None], _ONE)
        self._check_finite()
        return self.state()

    def state(self) -> ArmState:
        """The current state, as fresh arrays."""
        st = self._st[0]
        pa, pb, pc = st[S_PHI : S_PHI + 3].tolist()
        wa, wb, wc = st[S_OMEGA : S_OMEGA + 3].tolist()
        q = np.array([pa, pb - pa, pc - pb])
        return ArmState(
            time=float(st[S_TIME]),
            ee_pos=st[S_EE : S_EE + 2].copy(),
            joint_angles=q,
            joint_velocities=np.array([wa, wb - wa, wc - wb]),
            link_angles=np.array([pa, pb, pc]),
            pulley_angles=st[S_PULLEY : S_PULLEY + 3].copy(),
            pulley_velocities=st[S_PULLEY_VEL : S_PULLEY_VEL + 3].copy(),
            cable_tension=st[S_CABLE : S_CABLE + 3] / self.params.pulley_radius,
            joint_on_stop=(st[S_PUSHED : S_PUSHED + 3] != 0.0)
            | (np.abs(q) >= self.params.joint_limit - JOINT_STOP_TOLERANCE),
            cable_slack=st[S_PULLED : S_PULLED + 3] == 0.0,
            cable_at_slip=st[S_SLIPPED : S_SLIPPED + 3] != 0.0,
        )

    @property
    def time(self) -> float:
        """Simulated time since reset, in s."""
        return float(self._st[0, S_TIME])

    @property
    def pulley_work(self) -> float:
        """The work (J) the pulleys have done on the arm through the cables since reset."""
        return float(self._st[0, S_WORK])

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
        for body, u in zip(self._links, self._st[0, S_PULLEY : S_PULLEY + 3].tolist(), strict=True):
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

    # pymunk does not pickle its solver's warm-start impulses, so a pickled space would not step
    # like the original; a pickle holds the episode's start and pulley targets and replays them.
    def __getstate__(self) -> dict:
        return {"params": self.params, "initial": self._initial, "targets": self._targets}

    def __setstate__(self, state: dict) -> None:
        self.params = state["params"]
        self._bind(np.zeros((1, 4), dtype=np.int64), np.zeros((1, N_CONSTS)), np.zeros((1, N_STATE)))
        self.reset(**state["initial"])
        for target in state["targets"]:
            self.step(target)

    # ------------------------------------------------------------------ construction
    def _build(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> None:
        p = self.params
        self._steps = p.pymunk_steps  # raises ValueError for a cable the numerics cannot hold
        pool = getattr(self, "_pool", None)
        space = new_space(p) if pool is None else pool.space_for(p)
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
        bodies = ArmBodies.of(p)  # the point payload at the tip of link A is one rigid body with it
        for i in range(3):
            cog = (bodies.offsets[i], 0.0)
            body = pymunk.Body(bodies.masses[i], bodies.moments[i])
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

        # pymunk solves constraints in the order added: the pivots get the last word
        self._parts = (*links, *soft, *hard)
        if pool is None:
            space.add(*self._parts)
        else:
            pool.enter(self)  # added to the shared space when the batch next steps it
        self._space = space
        self._links = links
        metric = Chain.of_arm(p).metric
        cst = self._consts[0]
        cst[C_METRIC : C_METRIC + 6] = metric
        cst[C_LEVER : C_LEVER + 3] = bodies.gravity_row(p.gravity)
        cst[C_BETA], cst[C_K], cst[C_C] = p.joint_damping, p.cable_stiffness, p.cable_damping
        cst[C_CAP], cst[C_EDGE], cst[C_LIM] = p.cable_max_torque, p.backlash / 2, p.joint_limit
        # a stop's damper, so large against the chain's inertia that the stop is rigid
        cst[C_STOP] = 1e6 * metric[0] / p.sim_dt
        cst[C_REACH : C_REACH + 3] = bodies.reach
        cst[C_MASS : C_MASS + 3] = bodies.masses
        cst[C_MOMENT : C_MOMENT + 3] = bodies.moments
        cst[C_LENGTH], cst[C_HALF], cst[C_DT] = length, half, p.control_dt
        cst[C_RATE], cst[C_RANGE], cst[C_STEPS] = p.pulley_rate_limit, p.pulley_range, self._steps
        self._ptrs[0] = [_chipmunk.address(space), *(_chipmunk.address(b) for b in links)]
        st = self._st[0]
        st[:] = 0.0
        st[S_PHI : S_PHI + 3] = [float(a) for a in phi]
        st[S_OMEGA : S_OMEGA + 3] = [float(w) for w in omega]
        st[S_PULLEY : S_PULLEY + 3] = u
        kernels.tip(FUNCTIONS, self._ptrs[0], cst, st)


def new_space(p: ArmParams) -> pymunk.Space:
    """An empty pymunk space for arms with these parameters (gravity, solver iterations)."""
    space = pymunk.Space()
    space.gravity = (0.0, -p.gravity)
    space.iterations = p.solver_iterations
    return space


class SpacePool:
    """pymunk spaces shared by the arms of a batch that take the same pymunk step, gravity and
    solver iterations, so that one ``cpSpaceStep`` moves them all (``kernels.step_grouped``).

    Arms in one space never touch: there are no shapes, and the static body they hang from has
    no mass to move, so each arm moves bit for bit as in a space of its own, provided that its
    constraints keep their order in the space's constraint list (pymunk's solver runs them in that
    order). Chipmunk removes a constraint by moving the last one into its place, so ``sync``
    takes every arm after the first one leaving out of the space, last constraint first, and puts
    the ones that stay back in their order. A new arm joins when the batch next steps it, never
    while it is not stepped (its bodies would move without their cables).
    """

    def __init__(self) -> None:
        self.spaces: dict[tuple, pymunk.Space] = {}
        self.members: dict[tuple, list[ArmSim]] = {}
        self._pending: dict[int, tuple[tuple, ArmSim]] = {}
        self._leaving: set[int] = set()
        self.version = 0
        """Counts the changes of membership (the batch's groups are rebuilt when it moves)."""

    @staticmethod
    def key(p: ArmParams) -> tuple:
        return (p.pymunk_steps, p.control_dt, p.gravity, p.solver_iterations)

    def space_for(self, p: ArmParams) -> pymunk.Space:
        key = self.key(p)
        if key not in self.spaces:
            self.spaces[key] = new_space(p)
            self.members[key] = []
        return self.spaces[key]

    def enter(self, sim: ArmSim) -> None:
        self._pending[id(sim)] = (self.key(sim.params), sim)

    def release(self, sim: ArmSim) -> None:
        """``sim`` leaves its space (its env was reset and built a new plant)."""
        if self._pending.pop(id(sim), None) is None:
            self._leaving.add(id(sim))

    def sync(self, active: set[int]) -> None:
        """Take the leaving arms out and let the pending arms whose id is in ``active`` in."""
        if not self._leaving and not any(i in active for i in self._pending):
            return
        for key, members in self.members.items():
            space = self.spaces[key]
            gone = [m for m, sim in enumerate(members) if id(sim) in self._leaving]
            if gone:
                first = gone[0]
                tail = members[first:]
                for sim in reversed(tail):
                    space.remove(*reversed(sim._parts))
                members[first:] = [sim for sim in tail if id(sim) not in self._leaving]
                for sim in members[first:]:
                    space.add(*sim._parts)
        self._leaving.clear()
        for i, (key, sim) in list(self._pending.items()):
            if i in active:
                self.spaces[key].add(*sim._parts)
                self.members[key].append(sim)
                del self._pending[i]
        self.version += 1

    @property
    def changing(self) -> bool:
        """Some arm waits to join or to leave."""
        return bool(self._pending or self._leaving)


def _vec3(x: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr.copy()
