"""A batch of plants stepped in one compiled call: ``ArmBatch``.

Each arm is an ``ArmSim`` with its own parameters and pymunk space whose rows are views of the
batch's arrays (``cdra_gym.physics.kernels``), so that ``step`` moves every arm with one call and
arm i moves bit for bit as an ``ArmSim`` built alone with the same arguments.

>>> import numpy as np
>>> batch = ArmBatch([ArmParams(), ArmParams(payload_mass=0.2)])
>>> batch.step(batch.pulley_angles + 0.05)
>>> batch.ee_pos.shape, batch.time.tolist()
((2, 2), [0.005, 0.005])
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cdra_gym.physics import kernels
from cdra_gym.physics.kernels import N_CONSTS, N_STATE, S_CABLE, S_EE, S_OMEGA, S_PHI, S_PULLEY, S_PULLEY_VEL, S_TIME
from cdra_gym.physics.params import ArmParams
from cdra_gym.physics.sim import FUNCTIONS, ArmSim, ArmState

__all__ = ["ArmBatch"]


def _columns(start: int, n: int, doc: str) -> property:
    """A property of ``ArmBatch``: a copy of the state's columns ``start:start + n``, one row per arm."""
    return property(lambda self: self._states[:, start : start + n].copy(), doc=doc)


def _joints(start: int, doc: str) -> property:
    """A property of ``ArmBatch``: the joints' values from the links' absolute ones in the state's
    columns ``start:start + 3`` (each link's less the one before)."""

    def joints(self: ArmBatch) -> np.ndarray:
        a = self._states[:, start : start + 3]
        return np.stack([a[:, 0], a[:, 1] - a[:, 0], a[:, 2] - a[:, 1]], axis=1)

    return property(joints, doc=doc)


class ArmBatch:
    """N plants, each with its own ``ArmParams`` and start, stepped together.

    Args:
        params: one ArmParams per arm.
        joint_angles, pulley_angles, joint_velocities: (N, 3) starts (rad, rad/s), or None for
            ``ArmSim``'s defaults (the home pose, held against gravity, at rest).

    The array properties (``ee_pos``, ``joint_angles``, ...) are fresh (N, k) arrays, row i equal
    to ``arms[i].state()``'s field.
    """

    def __init__(
        self,
        params: Sequence[ArmParams],
        joint_angles: np.ndarray | None = None,
        pulley_angles: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
    ) -> None:
        params = list(params)
        if not params:
            raise ValueError("ArmBatch needs at least one ArmParams")
        n = len(params)
        starts = {}
        for name, value in (
            ("joint_angles", joint_angles),
            ("pulley_angles", pulley_angles),
            ("joint_velocities", joint_velocities),
        ):
            if value is not None:
                value = np.asarray(value, dtype=float)
                if value.shape != (n, 3):
                    raise ValueError(f"{name} must have shape ({n}, 3), got {value.shape}")
            starts[name] = value
        self._ptrs = np.zeros((n, 4), dtype=np.int64)
        self._consts = np.zeros((n, N_CONSTS))
        self._states = np.zeros((n, N_STATE))
        self._radius = np.array([p.pulley_radius for p in params])
        self._active = np.ones(n, dtype=np.bool_)
        self.arms = [
            ArmSim.in_rows(
                (self._ptrs[i : i + 1], self._consts[i : i + 1], self._states[i : i + 1]),
                p,
                **{k: None if v is None else v[i] for k, v in starts.items()},
            )
            for i, p in enumerate(params)
        ]

    def __len__(self) -> int:
        return len(self.arms)

    def step(self, pulley_targets: np.ndarray) -> None:
        """One control step of every arm, row i of ``pulley_targets`` (rad) for arm i (clipped to
        the range, at most the rate limit, as ``ArmSim.step``)."""
        targets = np.asarray(pulley_targets, dtype=float)
        if targets.shape != (len(self), 3):
            raise ValueError(f"pulley_targets must have shape ({len(self)}, 3), got {targets.shape}")
        if not np.isfinite(targets).all():
            raise ValueError("pulley_targets must be finite")
        for arm, row in zip(self.arms, targets, strict=True):
            arm._targets.append(row.copy())
        kernels.step_arms(FUNCTIONS, self._ptrs, self._consts, self._states, targets, self._active)
        if self._states[:, kernels.S_DIVERGED].any():
            i = int(np.flatnonzero(self._states[:, kernels.S_DIVERGED])[0])
            raise FloatingPointError(f"arm {i}: the simulation diverged at t={self.arms[i].time:.3f} s")

    def state(self, i: int) -> ArmState:
        """Arm i's state (``ArmSim.state``)."""
        return self.arms[i].state()

    time = property(lambda self: self._states[:, S_TIME].copy(), doc="(N,) simulated time, s.")
    ee_pos = _columns(S_EE, 2, "(N, 2) end-effector positions, m.")
    link_angles = _columns(S_PHI, 3, "(N, 3) absolute link angles, rad.")
    joint_angles = _joints(S_PHI, "(N, 3) joint angles (each link's angle to the one before), rad.")
    joint_velocities = _joints(S_OMEGA, "(N, 3) joint velocities, rad/s.")
    pulley_angles = _columns(S_PULLEY, 3, "(N, 3) pulley angles, rad.")
    pulley_velocities = _columns(S_PULLEY_VEL, 3, "(N, 3) pulley velocities, rad/s.")

    @property
    def cable_tension(self) -> np.ndarray:
        return self._states[:, S_CABLE : S_CABLE + 3] / self._radius[:, None]
