"""The dynamic surrogate: a NARX model on the static net's residual, trained in free run.

y_{k+1} = s(u_{k+1}) + g(r_{k-na+1..k}, u_{k+1}, du_{k-nb+3..k+1}) with r = y - s(u) (see
``agents.surrogates.DynamicSurrogate``). The static net s is the best static surrogate, frozen; only
g is trained. A NARX fitted one step ahead (series-parallel, fed measured outputs) reached a one-step
MSE of ~1e-8 m^2 here but drifted or diverged when fed its own outputs, so g is trained on the
free-run error instead (parallel mode): random windows of ``window`` steps (the MPC's prediction
horizon, Table 3) are simulated from measured histories and the MSE over the window is minimised
with Adam by backpropagation through time. The weights with the best free-run MSE on the validation
records are kept.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import torch

from agents.surrogates import DynamicSurrogate, MapMinMax, StaticSurrogate
from agents.sysid.lm import TanhMLP
from agents.sysid.metrics import fit_metrics
from agents.sysid.static import to_surrogate

Record = tuple[np.ndarray, np.ndarray]  # (u (T, 3), y (T, 2)), sample 0 the rest state


def residual_features(r: np.ndarray, u: np.ndarray, ks: np.ndarray, na: int, nb: int) -> np.ndarray:
    """Inputs of g for predicting sample k+1, for each k in ks: (len(ks), 2 na + 3 + 3 (nb - 1))."""
    rows = []
    for k in ks:
        uh = u[k - nb + 2 : k + 2]
        rows.append(np.concatenate([r[k - na + 1 : k + 1].ravel(), uh[-1], np.diff(uh, axis=0).ravel()]))
    return np.array(rows)


@dataclass
class DynamicResult:
    """Training record of the dynamic model: free-run MSE (m^2) per evaluation, time (s)."""

    iterations: int
    best_iteration: int
    seconds: float
    val_curve: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class FreeRun:
    """The settings of a training in free run (``train_free_run``)."""

    iterations: int = 300
    window: int = 60
    """Steps of each window simulated from a measured start."""
    batch: int = 64
    """Windows per Adam step."""
    lr: float = 3e-3
    eval_every: int = 25
    """Iterations between two validations (the last iteration is validated too)."""
    seed: int = 0
    """Of the net's first weights and of the windows' draws."""


Model = TypeVar("Model")


def train_free_run(
    name: str,
    net: torch.nn.Module,
    batch_loss: Callable[[np.random.Generator], torch.Tensor],
    model_now: Callable[[], Model],
    val_mse: Callable[[Model], float],
    training: FreeRun,
    progress: Any = None,
) -> tuple[Model, DynamicResult]:
    """Adam on ``net`` for ``training.iterations`` steps, each on ``batch_loss(rng)`` (a batch of
    windows drawn with ``rng``), ``model_now()`` validated every ``eval_every`` iterations; returns
    the model of the lowest validation MSE (the start's included) and the training record."""
    rng = np.random.default_rng(training.seed)
    opt = torch.optim.Adam(net.parameters(), lr=training.lr)
    best_model = model_now()
    best = val_mse(best_model)
    res = DynamicResult(0, 0, 0.0, [best])
    t0 = time.perf_counter()
    for it in range(1, training.iterations + 1):
        loss = batch_loss(rng)
        opt.zero_grad()
        loss.backward()
        opt.step()
        res.iterations = it
        if it % training.eval_every == 0 or it == training.iterations:
            model = model_now()
            val = val_mse(model)
            res.val_curve.append(val)
            if val < best:
                best, best_model, res.best_iteration = val, model, it
            if progress is not None:
                progress.set_postfix_str(f"{name} it {it} val free-run {val:.2e}", refresh=False)
        if progress is not None:
            progress.update(1)
    res.seconds = time.perf_counter() - t0
    return best_model, res


def fit_dynamic(
    static: StaticSurrogate,
    train: list[Record],
    validation: list[Record],
    na: int = 2,
    nb: int = 3,
    hidden: int = 16,
    training: FreeRun = FreeRun(),
    progress: Any = None,
) -> tuple[DynamicSurrogate, DynamicResult]:
    """Train the residual NARX g in free run; returns the surrogate and its training record."""
    window = training.window
    if na < 1 or nb < na + 1 or window < 1 or training.iterations < 1:
        raise ValueError(
            f"need na >= 1, nb >= na + 1, window >= 1, iterations >= 1 (got {na}, {nb}, {window}, {training.iterations})"
        )
    k0 = nb - 1  # first k with a full history
    for u, _ in train + validation:
        if len(u) < k0 + window + 2:
            raise ValueError(f"records must be longer than {k0 + window + 2} samples for window={window}")
    s = static.net
    seqs = [(u, y - s(u)) for u, y in train]
    ks = [np.arange(k0, len(u) - 1) for u, _ in seqs]
    feats = np.vstack([residual_features(r, u, k, na, nb) for (u, r), k in zip(seqs, ks, strict=True)])
    targets = np.vstack([r[k + 1] for (_, r), k in zip(seqs, ks, strict=True)])
    fx, fy = MapMinMax.fit(feats), MapMinMax.fit(targets)
    gx_min, gx_gain = torch.as_tensor(fx.x_min), torch.as_tensor(fx.gain)
    gy_min, gy_gain = torch.as_tensor(fy.x_min), torch.as_tensor(fy.gain)
    net = TanhMLP(feats.shape[1], hidden, 2, seed=training.seed)
    with torch.no_grad():  # start near the static model: g ~ the mean residual
        net.output_layer.weight.mul_(0.01)
        net.output_layer.bias.copy_(torch.as_tensor(fy.apply(targets.mean(axis=0))))

    def g(x: torch.Tensor) -> torch.Tensor:
        return (net((x - gx_min) * gx_gain - 1.0) + 1.0) / gy_gain + gy_min

    torch_seqs = [(torch.as_tensor(u), torch.as_tensor(r)) for u, r in seqs]

    def rollout(r0: torch.Tensor, u: torch.Tensor, steps: int) -> torch.Tensor:
        # r0 (B, na, 2) newest last; u (B, nb - 1 + steps, 3): u_{k-nb+2} .. u_{k+steps}
        rh, preds = r0, []
        for j in range(steps):
            uh = u[:, j : j + nb]
            x = torch.cat([rh.flatten(1), uh[:, -1], uh.diff(dim=1).flatten(1)], dim=1)
            p = g(x)
            preds.append(p)
            rh = torch.cat([rh[:, 1:], p[:, None]], dim=1)
        return torch.stack(preds, dim=1)

    def batch_loss(rng: np.random.Generator) -> torch.Tensor:
        r0s, us, tgts = [], [], []
        for _ in range(training.batch):
            u, r = torch_seqs[rng.integers(len(torch_seqs))]
            k = int(rng.integers(k0, len(u) - window - 1))
            r0s.append(r[k - na + 1 : k + 1])
            us.append(u[k - nb + 2 : k + window + 1])
            tgts.append(r[k + 1 : k + window + 1])
        pred = rollout(torch.stack(r0s), torch.stack(us), window)
        return torch.mean((pred - torch.stack(tgts)) ** 2)

    def model_now() -> DynamicSurrogate:
        return DynamicSurrogate(s, to_surrogate(net, fx, fy), na, nb)

    def val_mse(model: DynamicSurrogate) -> float:
        return float(np.mean([free_run_metrics(model, [rec])["mse"] for rec in validation]))

    return train_free_run("dynamic", net, batch_loss, model_now, val_mse, training, progress)


def free_run_metrics(model: DynamicSurrogate, records: list[Record]) -> dict[str, float]:
    """Free-run simulation of whole records from their rest state: the model never sees a measured
    output after the initial history; metrics over every simulated sample."""
    preds, targets = [], []
    k0 = model.nb - 1
    for u, y in records:
        y0 = y[k0 - model.na + 1 : k0 + 1]
        preds.append(model.simulate(y0, u[k0 + 1 :], u0_hist=u[1 : k0 + 1]))
        targets.append(y[k0 + 1 :])
    return fit_metrics(np.vstack(preds), np.vstack(targets))


def one_step_metrics(model: DynamicSurrogate, records: list[Record]) -> dict[str, float]:
    """One-step-ahead prediction from measured histories, metrics over the same samples as the
    free run."""
    preds, targets = [], []
    k0 = model.nb - 1
    s = model.static
    for u, y in records:
        r = y - s(u)
        ks = np.arange(k0, len(u) - 1)
        g = model.residual(residual_features(r, u, ks, model.na, model.nb))
        preds.append(s(u[ks + 1]) + g)
        targets.append(y[ks + 1])
    return fit_metrics(np.vstack(preds), np.vstack(targets))


def static_on_records(model: StaticSurrogate, records: list[Record], k0: int) -> dict[str, float]:
    """The static surrogate on the same samples as the dynamic model's free run."""
    u = np.vstack([u[k0 + 1 :] for u, _ in records])
    y = np.vstack([y[k0 + 1 :] for _, y in records])
    return fit_metrics(model.predict(u), y)
