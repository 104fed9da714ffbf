"""The surrogate as the plant: the paper's Fig. 8, where the network itself is controlled.

``SurrogatePlantEnv`` has the CDRA envs' action semantics, reference, ``reference_window`` and info
keys, so the same agent and the same evaluation loop run on it; states the network does not model
(joint angles, cable tensions) are reported as NaN.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cdra_gym.envs.cdra_env import ACTION_MODES
from cdra_gym.envs.references import validate_reference
from cdra_gym.physics import ArmParams, holding_pulley_angles, inverse_kinematics


class SurrogatePlantEnv(gym.Env):
    """Track ``reference`` with a surrogate network as the plant.

    Args:
        surrogate: static (y = f(u)) or dynamic (NARX, fed its own outputs) surrogate.
        reference: (N, 2) targets, m, one per 5 ms step.
        params: ArmParams for the pulleys' range and rate limit and the start pose.
        action_mode: "rate" or "position", as in the CDRA envs.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        surrogate: Any,
        reference: np.ndarray,
        params: ArmParams | None = None,
        action_mode: str = "rate",
    ) -> None:
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if getattr(surrogate, "kind", None) not in ("static", "dynamic"):
            raise ValueError("surrogate must have kind 'static' or 'dynamic'")
        self.surrogate = surrogate
        self.reference = validate_reference(reference)
        self.params = params or ArmParams()
        self.action_mode = action_mode
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.t = 0

    def reference_window(self, length: int, start: int | None = None) -> np.ndarray:
        """The next ``length`` reference points from ``start`` (default t + 1), last point repeated."""
        first = self.t + 1 if start is None else start
        idx = np.minimum(np.arange(first, first + length), len(self.reference) - 1)
        return self.reference[idx].copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        p = self.params
        q = inverse_kinematics(self.reference[0], p)
        self.u = np.clip(holding_pulley_angles(q, p), -p.pulley_range, p.pulley_range)
        self.t = 0
        if self.surrogate.kind == "static":
            self.y = np.asarray(self.surrogate.predict(self.u), float)
        else:
            # at rest: iterate the NARX model to its fixed point at the start inputs
            na, nb = int(self.surrogate.na), int(self.surrogate.nb)
            y = np.asarray(self.reference[0], float)
            uh = np.tile(self.u, (nb, 1))
            for _ in range(200):
                y = np.asarray(self.surrogate.step(np.tile(y, (na, 1)), uh), float)
            self._y_hist = np.tile(y, (na, 1))
            self._u_hist = uh
            self.y = y
        return self._obs(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.asarray(action, float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be a finite (3,) array, got {action!r}")
        a = np.clip(a, -1.0, 1.0)
        p = self.params
        target = self.u + a * p.pulley_rate_limit if self.action_mode == "rate" else a * p.pulley_range
        target = np.clip(target, -p.pulley_range, p.pulley_range)
        self.u = self.u + np.clip(target - self.u, -p.pulley_rate_limit, p.pulley_rate_limit)
        if self.surrogate.kind == "static":
            self.y = np.asarray(self.surrogate.predict(self.u), float)
        else:
            self._u_hist = np.vstack([self._u_hist[1:], self.u])
            self.y = np.asarray(self.surrogate.step(self._y_hist, self._u_hist), float)
            self._y_hist = np.vstack([self._y_hist[1:], self.y])
        self.t += 1
        err = self.reference[min(self.t, len(self.reference) - 1)] - self.y
        truncated = self.t >= len(self.reference) - 1
        return self._obs(), -math.hypot(err[0], err[1]), False, truncated, self._info()

    def _obs(self) -> np.ndarray:
        return self.y.astype(np.float32)

    def _info(self) -> dict[str, Any]:
        r = self.reference[min(self.t, len(self.reference) - 1)].copy()
        e = r - self.y
        nan3 = np.full(3, np.nan)
        return {
            "ee_pos": self.y.copy(),
            "ref_pos": r,
            "tracking_error": math.hypot(e[0], e[1]),
            "pulley_angles": self.u.copy(),
            "joint_angles": nan3.copy(),
            "link_angles": nan3.copy(),
            "joint_velocities": nan3.copy(),
            "cable_tension": nan3.copy(),
            "time": self.t * self.params.control_dt,
            "step": self.t,
        }
