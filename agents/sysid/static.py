"""The paper's static surrogate: 3 -> H tanh -> 2 fitted by Levenberg-Marquardt (section 2.3)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from agents.surrogates import MapMinMax, StaticSurrogate, TanhNet
from agents.sysid.lm import TanhMLP, TrainResult, train
from agents.sysid.metrics import fit_metrics


@dataclass(frozen=True)
class Split:
    """Sample indices of a random train/validation/test division (MATLAB's ``dividerand``)."""

    train: np.ndarray
    validation: np.ndarray
    test: np.ndarray

    def parts(self) -> dict[str, np.ndarray]:
        return {"train": self.train, "validation": self.validation, "test": self.test}


def divide_random(n: int, ratios: tuple[float, float, float], rng: np.random.Generator) -> Split:
    """Shuffle n samples into train/validation/test with the given ratios (which must sum to 1);
    sizes are rounded as ``dividerand`` does (validation and test rounded, train takes the rest)."""
    if n < 3:
        raise ValueError(f"need at least 3 samples to split, got {n}")
    ratios = tuple(float(r) for r in ratios)
    if len(ratios) != 3 or min(ratios) <= 0 or abs(sum(ratios) - 1.0) > 1e-9:
        raise ValueError(f"ratios must be three positive numbers summing to 1, got {ratios}")
    n_val = max(1, int(round(ratios[1] * n)))
    n_test = max(1, int(round(ratios[2] * n)))
    perm = rng.permutation(n)
    return Split(perm[n_val + n_test :], perm[:n_val], perm[n_val : n_val + n_test])


def to_surrogate(net: TanhMLP, x_scale: MapMinMax, y_scale: MapMinMax) -> TanhNet:
    """The numpy TanhNet holding a trained torch TanhMLP and its scalings."""
    sd = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    return TanhNet(
        sd["hidden_layer.weight"],
        sd["hidden_layer.bias"],
        sd["output_layer.weight"],
        sd["output_layer.bias"],
        x_scale,
        y_scale,
    )


def fit_static(
    u: np.ndarray,
    y: np.ndarray,
    split: Split,
    hidden: int,
    method: str = "lm",
    seed: int = 0,
    max_epochs: int | None = None,
    time_limit: float | None = None,
    progress: Any = None,
) -> tuple[StaticSurrogate, TrainResult, dict[str, dict[str, float]]]:
    """Fit a 3-H-2 tanh net on the train part (mapminmax fitted there), early-stopped on the
    validation part; returns the surrogate, the training record and Table 2's metrics per part."""
    x_scale, y_scale = MapMinMax.fit(u[split.train]), MapMinMax.fit(y[split.train])
    xs = torch.as_tensor(x_scale.apply(u))
    ys = torch.as_tensor(y_scale.apply(y))
    tr, va = torch.as_tensor(split.train), torch.as_tensor(split.validation)
    net = TanhMLP(3, hidden, 2, seed=seed)
    res = train(
        net, xs[tr], ys[tr], xs[va], ys[va], method, max_epochs=max_epochs, time_limit=time_limit, progress=progress
    )
    model = StaticSurrogate(to_surrogate(net, x_scale, y_scale))
    pred = model.predict(u)
    metrics = {name: fit_metrics(pred[idx], y[idx]) for name, idx in split.parts().items()}
    return model, res, metrics
