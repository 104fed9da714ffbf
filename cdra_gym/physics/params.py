"""Physical parameters of the cable-driven arm: the single source of physical truth.

Every default comes from the paper's Table 1 (parts) and Table 3 (control settings). Derived
quantities are properties, never defaults computed from other defaults.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from cdra_gym.physics.chain import Chain

N_LINKS_MOVING = 3  # links C, B, A; link D is the fixed base
N_PULLEYS = 3
MAX_PYMUNK_STEPS = 1000
"""Most pymunk steps per control step that ``ArmParams.pymunk_steps`` allows before it refuses the
parameters (a cable so stiff and so lightly damped would take minutes per simulated second)."""
MAX_TORQUE_TURN = 1.0
"""Largest turn, in rad, that the constant torques (a slipping cable's pull, gravity) may give the
chain's lightest mode in one pymunk step (``ArmParams.step_numbers``). Measured: with cable_max_tension,
link_mass or gravity changed alone, the least value that diverged is 7.6 (cable_max_tension=2e4)."""
MAX_INERTIA_CHANGE = 0.5
"""Largest relative change of the chain's mass matrix over one pymunk step in which the links turn at
the pulleys' top speed (``ArmParams.step_numbers``). Measured: with payload_mass changed alone the
plant diverges from 0.88 (5 kg) on and holds at 0.79 (4 kg)."""
MAX_MASS_SENSITIVITY = 10.0
"""Largest relative change of the chain's mass matrix per radian of a joint
(``ArmParams.mass_sensitivity``), whatever the step: a payload that heavy against its links whips
them faster than the pulleys move them. Measured: 9 (5 kg on the paper's links at 4 pymunk steps)
holds; in a random sweep, sets from 11 to 80 diverged with the other two numbers inside their bounds."""


@dataclass(frozen=True)
class ArmParams:
    """Physical parameters of the planar CDRA (paper Table 1 and Table 3 defaults).

    Link D is the fixed base along +x from the origin; links C, B and A hang on pivots at
    x = link_length, 2 link_length and 3 link_length, and the end effector is the far tip of
    link A. Cable i ends on link i and is wound on base pulley i.
    """

    link_length: float = 0.4
    """Length of each of links A to D, in m (Table 1: 400 mm)."""
    link_width: float = 0.06
    """Width of each link, in m (Table 1: 60 mm); used for the moment of inertia and rendering."""
    link_mass: float = 0.1
    """Mass of each link, in kg (Table 1: 100 g)."""
    pulley_radius: float = 0.1
    """Radius of each base pulley and of the idlers at the joints, in m (Table 1: 100 mm)."""
    pulley_mass: float = 0.1
    """Mass of each pulley, in kg (Table 1: 100 g); the pulleys are position servos (steppers)."""
    pulley_range: float = math.pi
    """Each pulley's angle stays within +-pulley_range, in rad (Table 1: -pi to pi)."""
    pulley_rate_limit: float = math.pi / 16
    """Largest pulley move per control step, in rad (Table 3: RateMax pi/16)."""
    cable_radius: float = 0.004
    """Cable radius, in m (Table 1: 4 mm); used for rendering."""
    joint_limit: float = math.pi / 3
    """Each revolute joint stays within +-joint_limit, in rad (Table 1: -pi/3 to pi/3)."""
    cable_stiffness: float = 1e5
    """Elasto-backlash spring constant of each cable, in N m/rad (Table 1)."""
    cable_damping: float = 1e3
    """Elasto-backlash damping constant of each cable, in N m s/rad (Table 1)."""
    backlash: float = math.pi / 3
    """Total backlash (deadband width) of each cable, in rad (Table 1)."""
    cable_max_tension: float = 500.0
    """Tension at which a cable slips on its pulley, in N (keeps joint stops hard; not in the paper)."""
    joint_damping: float = 0.002
    """Viscous friction of each revolute joint, in N m s/rad (internal friction; not in the paper)."""
    gravity: float = 9.81
    """Gravity along -y, in m/s^2 (the arm hangs in a vertical plane); 0 gives a horizontal arm."""
    payload_mass: float = 0.0
    """Point mass at the end effector, in kg."""
    control_dt: float = 0.005
    """Control step, in s (Table 3: sample time 0.005 s)."""
    substeps: int = 2
    """Least number of pymunk steps per control step; a stiffer or less damped cable gets more,
    chosen by ``pymunk_steps`` (the number actually taken)."""
    solver_iterations: int = 10
    """pymunk constraint solver iterations per step. The pivots are its only constraints, and the
    post-stabilisation projects its velocities onto the chain, which completes their solve, so
    the motion does not depend on this (measured: the same to 1e-7 m from 10 to 300)."""

    def __post_init__(self) -> None:
        positive = (
            "link_length",
            "link_width",
            "link_mass",
            "pulley_radius",
            "pulley_mass",
            "pulley_range",
            "pulley_rate_limit",
            "cable_radius",
            "joint_limit",
            "cable_stiffness",
            "cable_damping",
            "cable_max_tension",
            "control_dt",
        )
        non_negative = ("backlash", "joint_damping", "gravity", "payload_mass")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.generic) and np.ndim(value) == 0:  # np.float32(0.1), np.int64(3)
                value = value.item()
                object.__setattr__(self, f.name, value)  # plain Python numbers: hashable, JSON-ready
            if f.name in ("substeps", "solver_iterations"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ValueError(f"ArmParams.{f.name} must be a positive integer, got {value!r}")
                if f.name == "substeps" and value > MAX_PYMUNK_STEPS:
                    raise ValueError(
                        f"ArmParams.substeps must be at most {MAX_PYMUNK_STEPS} (MAX_PYMUNK_STEPS, pymunk steps per "
                        f"control step), got {value!r}"
                    )
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"ArmParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"ArmParams.{f.name} must be finite, got {value!r}")
            if f.name in positive and value <= 0:
                raise ValueError(f"ArmParams.{f.name} must be > 0, got {value!r}")
            if f.name in non_negative and value < 0:
                raise ValueError(f"ArmParams.{f.name} must be >= 0, got {value!r}")
        if self.joint_limit >= math.pi:
            raise ValueError(f"ArmParams.joint_limit must be < pi, got {self.joint_limit!r}")
        if self.backlash >= 2 * self.pulley_range:
            raise ValueError(
                f"ArmParams.backlash ({self.backlash!r} rad) must be below 2 * pulley_range "
                f"({2 * self.pulley_range!r} rad): the pulleys could not take up the slack"
            )

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def from_any(cls, params: ArmParams | Mapping[str, Any] | None) -> ArmParams:
        """An ArmParams from an ArmParams, a dict of field overrides, or None (the defaults)."""
        if params is None:
            return cls()
        if isinstance(params, cls):
            return params
        if isinstance(params, Mapping):
            return cls().replace(**params)
        raise ValueError(f"params must be an ArmParams or a dict of field overrides, got {type(params).__name__}")

    def replace(self, **changes: Any) -> ArmParams:
        """A copy with some fields changed; an unknown field name raises ValueError."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown ArmParams field(s) {unknown}; valid fields: {sorted(names)}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float | int]:
        """All fields as a plain dict (JSON-ready)."""
        return dataclasses.asdict(self)

    # ------------------------------------------------------------------ derived quantities
    @property
    def reach(self) -> float:
        """Distance from the origin to the end effector in the home pose, in m."""
        return 4 * self.link_length

    @property
    def home_ee(self) -> tuple[float, float]:
        """End-effector position in the home pose (all joints 0), in m."""
        return (self.reach, 0.0)

    @property
    def link_moment(self) -> float:
        """Moment of inertia of one link about its centre, in kg m^2 (solid bar)."""
        return self.link_mass * (self.link_length**2 + self.link_width**2) / 12.0

    @property
    def cable_time_constant(self) -> float:
        """Relaxation time of an engaged, overdamped cable, cable_damping / cable_stiffness, in s."""
        return self.cable_damping / self.cable_stiffness

    @property
    def payload_link_moment(self) -> float:
        """Moment of inertia of link A with the payload about link A's pivot, in kg m^2."""
        half = self.link_length / 2
        return self.link_moment + self.link_mass * half**2 + self.payload_mass * self.link_length**2

    @property
    def cable_damping_ratio(self) -> float:
        """Damping ratio of link A swinging on its cable with the rest of the arm held:
        c / (2 sqrt(k I)), I = payload_link_moment (the paper's cable: about 22, heavily overdamped)."""
        return self.cable_damping / (2 * math.sqrt(self.cable_stiffness * self.payload_link_moment))

    @functools.cached_property
    def pymunk_steps(self) -> int:
        """pymunk steps per control step: ``substeps`` or more, as the cables need.

        Engaged cables (stiffness k, damping c) make the chain a spring-mass system whose modes have
        s^2 + c mu s + k mu = 0, mu an eigenvalue of the inverse mass matrix in absolute link
        angles (largest over the joint range). The step h is the longest with

        * h |s_slow| <= 1, s_slow the slower root of the stiffest mode (sqrt(k mu) where it rings,
          about k / c where it is overdamped): the integrator resolves the motion (the damper is
          implicit, so the fast overdamped root needs no resolving);
        * h <= 2 c / k: then the explicit spring never gains the energy the implicit damper takes
          out, step by step (docs/physics.md, "Energy").

        Raises ValueError past ``MAX_PYMUNK_STEPS``, and where the step is too long for the chain's
        own numerics (``step_numbers``: a payload too heavy for its links, constant torques too large
        for their inertia).
        """
        mu = 1.0 / self._mass_eigenvalue_range()[0]
        k, c = self.cable_stiffness, self.cable_damping
        disc = 1.0 - 4.0 * k / (c * c * mu)
        slow = math.sqrt(k * mu) if disc <= 0 else 2.0 * k / (c * (1.0 + math.sqrt(disc)))
        rate = max(slow, k / (2.0 * c))
        n = max(self.substeps, math.ceil(self.control_dt * rate - 1e-9))
        if n > MAX_PYMUNK_STEPS:
            raise ValueError(
                f"ArmParams: cable_stiffness={self.cable_stiffness!r} N m/rad with cable_damping="
                f"{self.cable_damping!r} N m s/rad needs {n} pymunk steps per control step (at most "
                f"{MAX_PYMUNK_STEPS}): lower the stiffness, raise the damping or shorten control_dt"
            )
        self._check_step_numbers(n)
        return n

    def step_numbers(self, steps: int | None = None) -> dict[str, float]:
        """The three numbers that decide whether the cable solve holds the chain at a pymunk step of
        control_dt / steps (default: ``pymunk_steps``, which raises where one is past its bound).

        The cable solve (``ArmSim``, ``cdra_gym.physics.kernels``) is linear in the step: it takes the
        chain's mass matrix M, gravity and the centripetal terms at the start of the step, while the
        step ends at angles moved by h omega, and it solves the piecewise-linear cable law by Newton's
        method (12 iterations, more for a solve still far off: ``kernels.NEWTON_ITERATIONS``). Its error feeds back through the stiff elements (the joint stops, the
        cable dampers, which lock a link to its pulley), so once it is of the order of the step's own
        change the energy it makes grows from step to step and the state diverges (FloatingPointError
        mid-episode). With h the pymunk step, mu = 1 / (least eigenvalue of M over the joint range),
        the lightest mode's inverse inertia:

        * ``torque_turn`` = h^2 mu (F_slip + G) <= ``MAX_TORQUE_TURN``: the turn, in rad, that the
          torques which no damper answers within the step give the lightest mode in one step: a
          slipping cable pulls with the constant F = cable_max_tension * pulley_radius, and gravity
          with up to G = gravity * (the chain's weight times its lever about joint C). Past it the
          links sweep across their stops and deadband edges within one step: the Newton iteration
          runs out (``link_mass=1e-4``: 189 rad), gravity taken at the start of the step is far off
          (``gravity=1e6``: 379 rad). F_slip is F for a cable that can slip at all: its slip
          stretch F / k is below the largest stretch the arm can give it (``max_cable_stretch``: a
          pulley at one end of its range, its link at the far joint limits), or its slip speed
          F / c below the pulleys' top speed (pulley_max_speed). A cable that cannot reach its cap
          counts 0.
        * ``inertia_change`` = kappa h pulley_max_speed <= ``MAX_INERTIA_CHANGE``: how much the mass
          matrix changes, relative to itself, over a step in which the links turn at the pulleys'
          top speed: the error of taking it at the start of the step (``payload_mass=20``: 1.75).
        * ``mass_sensitivity`` = kappa <= ``MAX_MASS_SENSITIVITY``, whatever the step.

        The first two fall with the step (a larger ``substeps`` lowers them); the third is the
        chain's own. Measured margins: docs/physics.md ("What the numerics refuse").
        """
        n = self.pymunk_steps if steps is None else int(steps)
        h = self.control_dt / n
        least = self._mass_eigenvalue_range()[0]
        kappa = self.mass_sensitivity
        return {
            "torque_turn": h * h * (self._slip_torque + self.gravity_torque) / least,
            "inertia_change": kappa * h * self.pulley_max_speed,
            "mass_sensitivity": kappa,
        }

    @property
    def gravity_torque(self) -> float:
        """Largest gravity torque on a link's absolute angle, in N m: on link C's, the weight of the
        links and the payload times their lever about joint C with the arm level (``Chain.levers``)."""
        return float(self.gravity * Chain.of_arm(self).levers[0])

    @property
    def max_cable_stretch(self) -> float:
        """The largest stretch of a cable past its deadband edge that the arm can reach, in rad:
        pulley A at one end of its range and link A, whose absolute angle is the sum of three
        joint angles, at the other end of the joint limits (pulley_range + 3 joint_limit -
        backlash / 2)."""
        return self.pulley_range + 3 * self.joint_limit - self.backlash / 2

    @property
    def _slip_torque(self) -> float:
        """The slip torque F where a cable can slip, else 0 (see ``step_numbers``)."""
        cap = self.cable_max_torque
        slips = cap / self.cable_stiffness < self.max_cable_stretch or cap / self.cable_damping < self.pulley_max_speed
        return cap if slips else 0.0

    def _check_step_numbers(self, n: int) -> None:
        """ValueError naming the fields and the remedy where ``step_numbers`` at n steps exceeds a
        bound."""
        numbers = self.step_numbers(n)
        turn, change, kappa = numbers["torque_turn"], numbers["inertia_change"], numbers["mass_sensitivity"]
        problems = []
        load = f"payload_mass={self.payload_mass!r} kg on links of link_mass={self.link_mass!r} kg"
        if kappa > MAX_MASS_SENSITIVITY:
            problems.append(
                f"{load} makes the chain's inertia change by {kappa:.3g} times itself per radian of a joint "
                f"(at most {MAX_MASS_SENSITIVITY:g}): lower payload_mass or raise link_mass"
            )
        needed = n
        if change > MAX_INERTIA_CHANGE:
            needed = max(needed, math.ceil(n * change / MAX_INERTIA_CHANGE - 1e-9))
            problems.append(
                f"{load} (link_length={self.link_length!r} m) changes the chain's inertia by {change:.3g} of itself "
                f"in one pymunk step at the pulleys' top speed (at most {MAX_INERTIA_CHANGE:g}): lower payload_mass "
                f"or raise link_mass"
            )
        if turn > MAX_TORQUE_TURN:
            needed = max(needed, math.ceil(n * math.sqrt(turn / MAX_TORQUE_TURN) - 1e-9))
            slip = self._slip_torque
            pull = f"a slipping cable's pull (cable_max_tension={self.cable_max_tension!r} N) and " if slip else ""
            problems.append(
                f"{pull}gravity's (gravity={self.gravity!r} m/s^2) turn the chain (link_mass={self.link_mass!r} kg, "
                f"payload_mass={self.payload_mass!r} kg, link_length={self.link_length!r} m) by {turn:.3g} rad in one "
                f"pymunk step (at most {MAX_TORQUE_TURN:g}): "
                + ("lower cable_max_tension or gravity" if slip else "lower gravity")
                + " or raise link_mass"
            )
        if not problems:
            return
        remedy = ""
        if kappa <= MAX_MASS_SENSITIVITY and needed <= MAX_PYMUNK_STEPS:
            remedy = f"; or raise substeps to {needed} (pymunk steps per control step, now {n})"
        raise ValueError(
            f"ArmParams: the cable solve cannot hold this chain at {n} pymunk steps per control step: "
            + "; ".join(problems)
            + remedy
        )

    @property
    def slow_cable_rate(self) -> float:
        """How fast, in 1/s, the slowest mode of the arm on engaged cables settles: its decay rate
        c mu / 2 where it rings, its slow root about k / c where it is overdamped (s^2 + c mu s +
        k mu = 0, mu the least eigenvalue of the inverse mass matrix over the joint range; gravity
        left out). A feedback loop faster than this excites the mode (agents.nn_mpc uses it)."""
        mu = 1.0 / self._mass_eigenvalue_range()[1]
        k, c = self.cable_stiffness, self.cable_damping
        disc = 1.0 - 4.0 * k / (c * c * mu)
        return c * mu / 2.0 if disc <= 0 else 2.0 * k / (c * (1.0 + math.sqrt(disc)))

    def _mass_eigenvalue_range(self) -> tuple[float, float]:
        """Least and greatest eigenvalues of the chain's mass matrix in absolute link angles over a
        grid of the joint range (it depends on the joint angles of B and A only)."""
        least, greatest = math.inf, 0.0
        for mm, _, _ in self._mass_matrices():
            eig = np.linalg.eigvalsh(mm)
            least, greatest = min(least, float(eig[0])), max(greatest, float(eig[-1]))
        return least, greatest

    @functools.cached_property
    def mass_sensitivity(self) -> float:
        """kappa: the largest relative change of the chain's mass matrix M per radian of joint B or A
        (the largest |eigenvalue| of dM/dq against M, over a grid of the joint range). It grows with
        the payload against the links (1.65 for the paper's arm, 4.3 with 1 kg, 17.8 with 20 kg)."""
        kappa = 0.0
        for mm, d_b, d_a in self._mass_matrices():
            inv = np.linalg.inv(np.linalg.cholesky(mm))
            for d in (d_b, d_a):
                kappa = max(kappa, float(np.abs(np.linalg.eigvalsh(inv @ d @ inv.T)).max()))
        return kappa

    def _mass_matrices(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The chain's mass matrix in absolute link angles and its derivatives along the joint angles
        of B and A, (M, dM/dq_B, dM/dq_A), on a 9 x 9 grid of the joint range (``Chain``)."""
        chain = Chain.of_arm(self)
        grid = np.linspace(-self.joint_limit, self.joint_limit, 9)
        for qb, qa in itertools.product(grid, grid):
            yield chain.joint_mass_terms(qb, qa)

    @property
    def cable_max_torque(self) -> float:
        """Largest torque a cable transmits, cable_max_tension * pulley_radius, in N m."""
        return self.cable_max_tension * self.pulley_radius

    @property
    def pulley_max_speed(self) -> float:
        """Largest pulley speed, pulley_rate_limit / control_dt, in rad/s."""
        return self.pulley_rate_limit / self.control_dt

    @property
    def sim_dt(self) -> float:
        """pymunk step, control_dt / pymunk_steps, in s."""
        return self.control_dt / self.pymunk_steps
