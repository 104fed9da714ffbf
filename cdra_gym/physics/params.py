"""Physical parameters of the cable-driven arm: the single source of physical truth.

Every default comes from the paper's Table 1 (parts) and Table 3 (control settings). Derived
quantities are properties, never defaults computed from other defaults.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

N_LINKS_MOVING = 3  # links C, B, A; link D is the fixed base
N_PULLEYS = 3
MAX_PYMUNK_STEPS = 1000
"""Most pymunk steps per control step that ``ArmParams.pymunk_steps`` allows before it refuses the
parameters (a cable so stiff and so lightly damped would take minutes per simulated second)."""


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

        Raises ValueError past ``MAX_PYMUNK_STEPS``.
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
        return n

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
        m, half, length = self.link_mass, self.link_length / 2, self.link_length
        mp = self.payload_mass
        m2 = m + mp
        xc = mp * half / m2
        reach = (half, half, half + xc)
        moments = (self.link_moment, self.link_moment, self.link_moment + m * xc**2 + mp * (half - xc) ** 2)
        masses = (m, m, m2)
        d0 = masses[0] * reach[0] ** 2 + (masses[1] + m2) * length**2 + moments[0]
        d1 = masses[1] * reach[1] ** 2 + m2 * length**2 + moments[1]
        d2 = m2 * reach[2] ** 2 + moments[2]
        k01, k02 = (masses[1] * reach[1] + m2 * length) * length, m2 * reach[2] * length
        least, greatest = math.inf, 0.0
        grid = np.linspace(-self.joint_limit, self.joint_limit, 9)
        for qb, qa in itertools.product(grid, grid):
            mm = np.array(
                [
                    [d0, k01 * math.cos(qb), k02 * math.cos(qb + qa)],
                    [k01 * math.cos(qb), d1, k02 * math.cos(qa)],
                    [k02 * math.cos(qb + qa), k02 * math.cos(qa), d2],
                ]
            )
            eig = np.linalg.eigvalsh(mm)
            least, greatest = min(least, float(eig[0])), max(greatest, float(eig[-1]))
        return least, greatest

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
