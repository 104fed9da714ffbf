"""The tanh net n_in -> H tanh -> n_out with its scalings, as every learned surrogate holds it."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from agents.surrogates.scaling import MapMinMax


@dataclass(frozen=True)
class TanhNet:
    """Weights of n_in -> H tanh -> n_out in scaled coordinates, with the scalings around it."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    x_scale: MapMinMax
    y_scale: MapMinMax

    @property
    def n_in(self) -> int:
        return int(self.w1.shape[1])

    @property
    def hidden(self) -> int:
        return int(self.w1.shape[0])

    @property
    def n_out(self) -> int:
        return int(self.w2.shape[0])

    @cached_property
    def _folded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        # the scalings folded into the weights once per net: y = W2 tanh(W1 x - k1 + b1) + b2 + y0
        # in physical units, with W1 = w1 gx, k1 = w1 (x0 gx), W2 = w2 / gy, b2 = b2 / gy
        gx, gy = self.x_scale.gain, self.y_scale.gain
        x0 = self.x_scale.x_min - self.x_scale.y_min / gx  # scaled x = (x - x0) gx
        y0 = self.y_scale.x_min - self.y_scale.y_min / gy  # y = z / gy + y0
        return self.w1 * gx[None, :], self.w1 @ (x0 * gx), self.b1, self.w2 / gy[:, None], self.b2 / gy, y0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Outputs (..., n_out) in physical units for inputs (..., n_in)."""
        w1, k1, b1, w2, b2, y0 = self._folded
        return np.tanh(np.asarray(x, dtype=float) @ w1.T - k1 + b1) @ w2.T + b2 + y0

    def value_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Output (n_out,) and d output / d x (n_out, n_in) at one input x (n_in,), in one pass."""
        w1, k1, b1, w2, b2, y0 = self._folded
        a = np.tanh(w1 @ np.asarray(x, dtype=float) - k1 + b1)
        return w2 @ a + b2 + y0, (w2 * (1.0 - a * a)) @ w1

    def jacobians(self, x: np.ndarray) -> np.ndarray:
        """d output / d x for inputs x (N, n_in): shape (N, n_out, n_in)."""
        w1, k1, b1, w2, _, _ = self._folded
        a = np.tanh(np.asarray(x, dtype=float) @ w1.T - k1 + b1)
        return np.einsum("oh,nh,hi->noi", w2, 1.0 - a * a, w1)

    def torch_function(self) -> Callable[[Any], Any]:
        """The net as a torch function of one input (n_in,) in physical units, written from the
        stored weights and scalings (not the folded ones), for autograd checks of the Jacobian."""
        import torch

        w1, b1, w2, b2 = (torch.tensor(np.asarray(a, float)) for a in (self.w1, self.b1, self.w2, self.b2))
        xs, ys = self.x_scale, self.y_scale
        xg, xm = torch.tensor(xs.gain), torch.tensor(np.asarray(xs.x_min, float))
        yg, ym = torch.tensor(ys.gain), torch.tensor(np.asarray(ys.x_min, float))

        def f(x: Any) -> Any:
            h = torch.tanh(w1 @ ((x - xm) * xg + xs.y_min) + b1)
            return (w2 @ h + b2 - ys.y_min) / yg + ym

        return f

    def state_dict(self, prefix: str) -> dict[str, np.ndarray]:
        return {
            f"{prefix}hidden_layer.weight": self.w1,
            f"{prefix}hidden_layer.bias": self.b1,
            f"{prefix}output_layer.weight": self.w2,
            f"{prefix}output_layer.bias": self.b2,
            f"{prefix}x_min": self.x_scale.x_min,
            f"{prefix}x_max": self.x_scale.x_max,
            f"{prefix}y_min": self.y_scale.x_min,
            f"{prefix}y_max": self.y_scale.x_max,
        }

    @classmethod
    def from_state_dict(cls, sd: Mapping[str, np.ndarray], prefix: str, shape: tuple[int, int, int]) -> TanhNet:
        """Rebuild from arrays; shape = (n_in, hidden, n_out) from the metadata, checked."""
        n_in, hidden, n_out = shape
        expect = {
            "hidden_layer.weight": (hidden, n_in),
            "hidden_layer.bias": (hidden,),
            "output_layer.weight": (n_out, hidden),
            "output_layer.bias": (n_out,),
            "x_min": (n_in,),
            "x_max": (n_in,),
            "y_min": (n_out,),
            "y_max": (n_out,),
        }
        arrays = {}
        for name, shp in expect.items():
            key = prefix + name
            if key not in sd:
                raise KeyError(f"missing tensor {key!r}")
            arr = np.asarray(sd[key], dtype=float)
            if arr.shape != shp:
                raise KeyError(f"tensor {key!r} has shape {arr.shape}, the metadata says {shp}")
            if not np.all(np.isfinite(arr)):
                raise KeyError(f"tensor {key!r} is not finite")
            arrays[name] = arr
        return cls(
            arrays["hidden_layer.weight"],
            arrays["hidden_layer.bias"],
            arrays["output_layer.weight"],
            arrays["output_layer.bias"],
            MapMinMax(arrays["x_min"], arrays["x_max"]),
            MapMinMax(arrays["y_min"], arrays["y_max"]),
        )


def as_inputs(u: np.ndarray, width: int, name: str) -> tuple[np.ndarray, bool]:
    """u as a float array of shape (width,) or (N, width), and whether it was a single row."""
    arr = np.asarray(u, dtype=float)
    if arr.shape[-1:] != (width,) or arr.ndim not in (1, 2):
        raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr, arr.ndim == 1
