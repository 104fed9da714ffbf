"""The NN-MPC's output-disturbance estimator: offset-free feedback (MATLAB MPC's default).

The QP predicts y = model + d; d is the part of the measurement the model does not explain,
filtered: d starts at the first model error, then d += gain (y - model - d) each step. The gain is
set by the plant's cables (``MPCConfig.estimator_gain``): the estimator closes a loop around a
surrogate that has no cable dynamics, and a loop faster than the slowest cable mode settles pumps
that mode into a growing oscillation (docs/mpc.md).
"""

from __future__ import annotations

import numpy as np


class OutputDisturbance:
    """d, the output disturbance (m, shape (2,)), estimated from the model's errors.

    Args:
        gain: the filter's gain in (0, 1] (1: deadbeat, the whole last model error). It may be
            changed between steps (the adaptive NN-MPC follows its estimated cable).
    """

    def __init__(self, gain: float) -> None:
        self.gain = float(gain)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate: the next ``update`` starts it at that step's model error."""
        self.d = np.zeros(2)
        self._started = False

    def update(self, y: np.ndarray, y_model: np.ndarray, restart: bool = False) -> np.ndarray:
        """Take in the measured output y and the model's estimate of it (m); return d. The first
        update (or one with ``restart``: the episode's step 0) takes the whole model error."""
        if restart or not self._started:
            self.d = y - y_model
            self._started = True
        else:
            self.d += self.gain * (y - y_model - self.d)
        return self.d
