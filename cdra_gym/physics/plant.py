"""The contract between an env and the plant it drives (``ArmSim``, or a learned surrogate)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from cdra_gym.physics.sim import ArmState


@runtime_checkable
class Plant(Protocol):
    """Anything the CDRA envs can drive: ``ArmSim`` is the reference implementation.

    ``step`` moves the pulleys towards the targets as ``actuation.realised_pulley_angles`` says
    (clipped to +-pulley_range, at most pulley_rate_limit per control step) and advances one
    control step. A plant that does not model some of ArmState's entries reports NaN there.
    """

    def reset(
        self,
        joint_angles: np.ndarray | None = None,
        pulley_angles: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
    ) -> ArmState: ...

    def step(self, pulley_targets: np.ndarray) -> ArmState: ...

    def state(self) -> ArmState: ...
