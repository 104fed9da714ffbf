"""What the state-space surrogates share: the state of the links and the end effector it gives."""

from __future__ import annotations

import numpy as np

from cdra_gym.physics.chain import tip, tip_jacobian


class LinkState:
    """State ``x`` (6,): the absolute link angles phi (rad) and speeds omega (rad/s), C, B, A; the
    output is the end effector of a fixed base link and three links of ``link_length``."""

    link_length: float

    @staticmethod
    def initial_state(link_angles: np.ndarray, link_speeds: np.ndarray | None = None) -> np.ndarray:
        """x (6,) from measured absolute link angles (rad) and speeds (rad/s, default at rest)."""
        phi = np.asarray(link_angles, dtype=float).reshape(3)
        w = np.zeros(3) if link_speeds is None else np.asarray(link_speeds, dtype=float).reshape(3)
        return np.concatenate([phi, w])

    def output(self, x: np.ndarray) -> np.ndarray:
        """End effector (m), (2,) for x (6,) or (..., 2) for states (..., 6)."""
        return tip(np.asarray(x, dtype=float)[..., :3], self.link_length)

    def output_jacobian(self, x: np.ndarray) -> np.ndarray:
        """d y / d x (2, 6) at x (6,)."""
        return np.hstack([tip_jacobian(np.asarray(x, dtype=float)[:3], self.link_length), np.zeros((2, 3))])
