"""Physical parameters of the cable-driven arm: the single source of physical truth.

Every default comes from the paper's Table 1 (parts) and Table 3 (control settings). Derived
quantities are properties, never defaults computed from other defaults.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

N_LINKS_MOVING = 3  # links C, B, A; link D is the fixed base
N_PULLEYS = 3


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
    """pymunk steps per control step."""
    solver_iterations: int = 300
    """pymunk constraint solver iterations per step (fewer are faster but let impacts add energy)."""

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
    def pivots_x(self) -> tuple[float, float, float]:
        """x of the pivots of links C, B, A in the home pose, in m."""
        return (self.link_length, 2 * self.link_length, 3 * self.link_length)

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
        """Relaxation time of an engaged cable, cable_damping / cable_stiffness, in s."""
        return self.cable_damping / self.cable_stiffness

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
        """pymunk step, control_dt / substeps, in s."""
        return self.control_dt / self.substeps
