"""Training of one-hidden-layer tanh nets: Levenberg-Marquardt (as MATLAB's ``trainlm``) and Adam.

The LM loop is the maintained ``torch-levenberg-marquardt`` package (damped Gauss-Newton on the
squared error, damping x0.1 on success and x10 on failure from 1e-3 to 1e10, the same schedule as
``trainlm``'s mu). Only its Jacobian is replaced: the package differentiates the residuals with
``vmap(jacrev)``, one reverse pass per residual, which costs ~0.2 s per epoch on 15k samples here;
the net has one hidden layer, so the Jacobian is written out in closed form (``tanh_mlp_jacobian``,
checked against autograd in tests/test_sysid.py) and an epoch takes milliseconds.

Both trainers stop as ``trainlm`` does: at ``max_epochs``, or after ``max_fail`` epochs in a row
without a new best validation MSE (validation-based early stopping), or when the damping reaches
its ceiling; the weights with the best validation MSE are kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch_levenberg_marquardt.damping import StandardDampingStrategy
from torch_levenberg_marquardt.training import LevenbergMarquardtModule


class TanhMLP(torch.nn.Module):
    """n_in -> hidden tanh -> n_out, in the scaled ([-1, 1]) coordinates; float64."""

    def __init__(self, n_in: int, hidden: int, n_out: int, seed: int = 0) -> None:
        super().__init__()
        self.hidden_layer = torch.nn.Linear(n_in, hidden, dtype=torch.float64)
        self.output_layer = torch.nn.Linear(hidden, n_out, dtype=torch.float64)
        nguyen_widrow_(self.hidden_layer, np.random.default_rng(seed))
        g = torch.Generator().manual_seed(seed)
        bound = 1.0 / np.sqrt(hidden)
        with torch.no_grad():
            self.output_layer.weight.uniform_(-bound, bound, generator=g)
            self.output_layer.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.output_layer(torch.tanh(self.hidden_layer(x)))


def nguyen_widrow_(layer: torch.nn.Linear, rng: np.random.Generator) -> None:
    """Nguyen-Widrow initialisation of a tanh layer for inputs in [-1, 1] (MATLAB's ``initnw``):
    random unit directions scaled by 0.7 H^(1/n), biases spreading the active regions."""
    hidden, n_in = layer.weight.shape
    beta = 0.7 * hidden ** (1.0 / n_in)
    w = rng.uniform(-1, 1, (hidden, n_in))
    w *= beta / np.linalg.norm(w, axis=1, keepdims=True)
    b = beta * np.linspace(-1, 1, hidden) * rng.choice([-1.0, 1.0], hidden) if hidden > 1 else np.zeros(1)
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(w))
        layer.bias.copy_(torch.as_tensor(b))


def tanh_mlp_jacobian(net: TanhMLP, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Outputs (N, n_out) and d outputs / d params, (N * n_out, n_params), rows ordered sample-major
    (as ``residuals.view(-1)``), columns in ``named_parameters`` order (W1, b1, W2, b2)."""
    w2 = net.output_layer.weight
    a = torch.tanh(net.hidden_layer(x))  # (N, H)
    out = net.output_layer(a)
    n, hidden = a.shape
    n_out = w2.shape[0]
    da = w2[None, :, :] * (1 - a * a)[:, None, :]  # (N, O, H): d out_o / d pre-activation_h
    j_w1 = (da[:, :, :, None] * x[:, None, None, :]).reshape(n, n_out, -1)
    j_b1 = da
    eye = torch.eye(n_out, dtype=x.dtype)
    j_w2 = (eye[None, :, :, None] * a[:, None, None, :]).reshape(n, n_out, -1)
    j_b2 = eye.expand(n, n_out, n_out)
    jac = torch.cat([j_w1, j_b1, j_w2, j_b2], dim=2).reshape(n * n_out, -1)
    return out, jac


class _AnalyticLM(LevenbergMarquardtModule):
    """The package's LM step with the closed-form Jacobian of a TanhMLP (residual = output - target)."""

    def _compute_jacobian(self, inputs: Any, targets: Any, param_indices: torch.Tensor | None):  # noqa: D401
        if param_indices is not None:  # pragma: no cover - not used here
            raise NotImplementedError("parameter selection is not supported with the analytic Jacobian")
        outputs, jac = tanh_mlp_jacobian(self._model, inputs)
        residuals = self.loss_fn.residuals(outputs, targets).reshape(-1, 1)
        return jac, residuals, outputs


@dataclass
class TrainResult:
    """What a training run did: per-epoch MSE in scaled units, stop reason, time (s)."""

    method: str
    epochs: int
    best_epoch: int
    stop_reason: str
    seconds: float
    train_curve: list[float] = field(default_factory=list)
    val_curve: list[float] = field(default_factory=list)
    time_curve: list[float] = field(default_factory=list)


def _val_mse(net: torch.nn.Module, x: torch.Tensor, y: torch.Tensor) -> float:
    with torch.no_grad():
        return float(torch.mean((net(x) - y) ** 2))


STOPPING = {"lm": (1000, 6), "adam": (5000, 200)}
"""Each method's default ``max_epochs`` and ``max_fail`` (LM's are ``trainlm``'s)."""


def train(
    net: TanhMLP,
    x: torch.Tensor,
    y: torch.Tensor,
    x_val: torch.Tensor,
    y_val: torch.Tensor,
    method: str = "lm",
    max_epochs: int | None = None,
    max_fail: int | None = None,
    lr: float = 1e-2,
    time_limit: float | None = None,
    progress: Any = None,
) -> TrainResult:
    """Full-batch LM (``method="lm"``) or Adam (``"adam"``, learning rate ``lr``) on the scaled data,
    the same loss (MSE in scaled units) for both, early-stopped on the validation MSE; restores the
    best. ``max_epochs`` and ``max_fail`` default to the method's (``STOPPING``)."""
    if method not in STOPPING:
        raise ValueError(f"method must be 'lm' or 'adam', got {method!r}")
    default_epochs, default_fail = STOPPING[method]
    max_epochs = default_epochs if max_epochs is None else max_epochs
    max_fail = default_fail if max_fail is None else max_fail
    if max_epochs < 1 or max_fail < 1:
        raise ValueError(f"max_epochs and max_fail must be >= 1, got {max_epochs}, {max_fail}")
    if method == "lm":
        lm = _AnalyticLM(
            net,
            damping_strategy=StandardDampingStrategy(starting_value=1e-3, dec_factor=0.1, inc_factor=10.0),
            solve_method="cholesky",
            use_vmap=False,
        )

        def step() -> tuple[torch.Tensor, bool]:
            return lm.training_step(x, y)[1:3]

    else:
        opt = torch.optim.Adam(net.parameters(), lr=lr)

        def step() -> tuple[torch.Tensor, bool]:
            opt.zero_grad()
            loss = torch.mean((net(x) - y) ** 2)
            loss.backward()
            opt.step()
            return loss.detach(), False

    return _loop(method, net, step, x_val, y_val, max_epochs, max_fail, time_limit, progress)


def _loop(method, net, step, x_val, y_val, max_epochs, max_fail, time_limit, progress) -> TrainResult:
    best = _val_mse(net, x_val, y_val)
    best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    res = TrainResult(method, 0, 0, "max_epochs", 0.0)
    fails = 0
    t0 = time.perf_counter()
    for epoch in range(1, max_epochs + 1):
        loss, stop = step()
        val = _val_mse(net, x_val, y_val)
        res.epochs = epoch
        res.train_curve.append(float(loss))
        res.val_curve.append(val)
        res.time_curve.append(time.perf_counter() - t0)
        if progress is not None:
            progress.set_postfix_str(f"{method} epoch {epoch} val {val:.2e}", refresh=False)
        if val < best:
            best, fails, res.best_epoch = val, 0, epoch
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            fails += 1
        if stop:
            res.stop_reason = "damping ceiling"
            break
        if fails >= max_fail:
            res.stop_reason = f"validation failed {max_fail} times"
            break
        if time_limit is not None and res.time_curve[-1] > time_limit:
            res.stop_reason = "time limit"
            break
    net.load_state_dict(best_state)
    res.seconds = time.perf_counter() - t0
    return res
