"""The NN-MPC's safeguard: past a measured tracking error, a backup law takes the arm for the rest
of the episode.

It is a net for plants the surrogate does not fit at all, not a tracking law: the threshold lies
above the start transients of a soft cable with a heavy payload and below a diverging loop
(``MPCConfig.fallback_error``, docs/mpc.md). The NN-MPC hands over to ik-pi, taking over from the
measured pose, with its moves held to the MPC's own rate, input and acceleration bounds; the
adaptive NN-MPC hands over to the adaptive ik-bc, which shares its estimator and moves by its own
law.
"""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np


class Backup(Protocol):
    """The law a safeguard hands the arm to: an agent (``reset``, ``act``)."""

    def reset(self, env: gym.Env) -> None: ...

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray: ...


class Safeguard:
    """Hand the arm to ``backup`` once ``info["tracking_error"]`` exceeds ``threshold`` (m).

    Args:
        threshold: the measured end-effector error that trips it, m.
        backup: the agent that acts from then on; it is reset with the env at the episode's start.
        take_over: at the trip, restart the backup from the measured joint angles
            (``backup.take_over(env, q)``, as ``agents.classical.IKPIAgent`` has) where the plant
            reports them.
        bounded: the backup's moves are held to the MPC's bounds (the NN-MPC applies them);
            False: its actions are applied as they are.
    """

    def __init__(self, threshold: float, backup: Backup, take_over: bool = True, bounded: bool = True) -> None:
        self.threshold = float(threshold)
        self.backup = backup
        self.take_over = take_over
        self.bounded = bounded
        self.step: int | None = None
        self._env: gym.Env | None = None

    def reset(self, env: gym.Env) -> None:
        """A new episode: the backup reset for ``env`` (from the pose the env started the arm at)."""
        self._env = env
        self.backup.reset(env)
        self.step = None

    def engaged(self, info: dict[str, Any]) -> bool:
        """Whether the backup has the arm at this step (it keeps it once it took it)."""
        if self.step is None and info["tracking_error"] > self.threshold:
            self.step = int(info["step"])
            if self.take_over:
                q = np.asarray(info["joint_angles"], float)
                if np.all(np.isfinite(q)):
                    self.backup.take_over(self._env, q)  # from the pose the arm is in
        return self.step is not None

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The backup's action for this step."""
        return self.backup.act(obs, info)
