"""MATLAB's ``mapminmax`` scaling, as the paper's nets use it inside (inputs and outputs)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class MapMinMax:
    """MATLAB's ``mapminmax``: each row x -> (ymax - ymin) (x - xmin) / (xmax - xmin) + ymin.

    Fitted on the training inputs; [ymin, ymax] = [-1, 1]. A constant row (xmax == xmin) passes
    through shifted by its value, as MATLAB does.
    """

    x_min: np.ndarray
    x_max: np.ndarray
    y_min: float = -1.0
    y_max: float = 1.0

    @classmethod
    def fit(cls, x: np.ndarray) -> MapMinMax:
        """The scaling for data x of shape (N, d)."""
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[0] < 1 or not np.all(np.isfinite(x)):
            raise ValueError(f"mapminmax needs a finite (N, d) array, got shape {x.shape}")
        return cls(x.min(axis=0), x.max(axis=0))

    @property
    def gain(self) -> np.ndarray:
        span = self.x_max - self.x_min
        return np.where(span > 0, (self.y_max - self.y_min) / np.where(span > 0, span, 1.0), 1.0)

    def apply(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, dtype=float) - self.x_min) * self.gain + self.y_min

    def reverse(self, z: np.ndarray) -> np.ndarray:
        return (np.asarray(z, dtype=float) - self.y_min) / self.gain + self.x_min

    def to_dict(self) -> dict[str, Any]:
        return {"x_min": self.x_min.tolist(), "x_max": self.x_max.tolist(), "y_min": self.y_min, "y_max": self.y_max}
