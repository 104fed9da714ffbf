"""The deadband surrogate (``agents.surrogates.DeadbandSurrogate``), trained in free run.

The model's play operator, joint stops and kinematics are the plant's known geometry; only the net
g (what moves a free link) is trained. It starts at g = 0 (links coasting without friction, the
physics-only model) and is fitted by backpropagation through time on random windows simulated
from the measured state (link angles and speeds) at their first sample, minimising the MSE of the
end effector and of the link angles (times link_length^2, so both are in m^2) over the window with
Adam. The weights with the best free-run MSE over the whole validation records are kept.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from agents.surrogates import DeadbandSurrogate, MapMinMax
from agents.surrogates.deadband import deadband_step, net_inputs
from agents.sysid.dynamic import DynamicResult, FreeRun, train_free_run
from agents.sysid.lm import TanhMLP
from agents.sysid.metrics import fit_metrics
from agents.sysid.static import to_surrogate
from cdra_gym.physics import ArmParams
from cdra_gym.physics.chain import tip

StateRecord = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(u (T, 3), y (T, 2), x (T, 6)): pulley angles, end effector and measured state (link angles,
link speeds) of one record, sample 0 the rest state."""


def state_records(ds: Any) -> list[StateRecord]:
    """The records of a ``Dataset`` with their measured states; needs ``ds.state0`` (the rest
    states, recorded by ``generate``). The speeds are the mean over each control step,
    (phi_k - phi_{k-1}) / dt, as the model defines them (the instantaneous speeds jump where a
    cable or a stop catches a link within the step)."""
    if "link_angles" not in ds.state0:
        raise ValueError("the dataset has no rest states (state0): regenerate it with agents.sysid.data.generate")
    out = []
    for r, (u, y) in enumerate(ds.records()):
        m = ds.record == r
        phi = np.vstack([ds.state0["link_angles"][r], ds.extra["link_angles"][m]])
        w0 = np.cumsum(ds.state0["joint_velocities"][r])
        out.append((u, y, np.hstack([phi, np.vstack([w0, np.diff(phi, axis=0) / ds.metadata["dt"]])])))
    return out


def features(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The net's inputs (q, omega, u - phi) for states x (N, 6) and pulley angles u (N, 3)."""
    return net_inputs(x[:, :3], x[:, 3:], u)


def free_run(model: DeadbandSurrogate, rec: StateRecord) -> np.ndarray:
    """The model's end effector along a whole record from its rest state: y_1..y_T (T, 2)."""
    u, _, x = rec
    return model.simulate(x[0], u[1:])


def deadband_metrics(model: DeadbandSurrogate, records: list[StateRecord]) -> dict[str, float]:
    """Free run over whole records from rest (the model sees no measured output after x_0)."""
    return fit_metrics(np.vstack([free_run(model, r) for r in records]), np.vstack([r[1][1:] for r in records]))


def horizon_metrics(
    model: DeadbandSurrogate, static: Any, records: list[StateRecord], horizon: int, stride: int = 10
) -> dict[str, Any]:
    """Predictions ``horizon`` steps ahead from the measured state, as the NN-MPC makes them: from every
    ``stride``-th sample k of each record, the model runs from x_k along u_{k+1..k+horizon}; scored
    (MSE, R) against the end effector there, beside the static net on the very same samples."""
    starts, pred, stat, meas = [], [], [], []
    for u, y, x in records:
        for k in range(0, len(u) - horizon - 1, stride):
            starts.append((x[k], u[k + 1 : k + horizon + 1]))
            stat.append(static.predict(u[k + 1 : k + horizon + 1]))
            meas.append(y[k + 1 : k + horizon + 1])
    if not meas:
        raise ValueError(f"records must be longer than horizon + 1 = {horizon + 1} samples")
    if getattr(model, "batched", False):  # all windows in one free run
        pred = list(model.simulate(np.array([s[0] for s in starts]), np.array([s[1] for s in starts])))
    else:
        pred = [model.simulate(x0, us) for x0, us in starts]
    y = np.vstack(meas)
    return {
        "horizon": int(horizon),
        "stride": int(stride),
        "windows": len(meas),
        "model": fit_metrics(np.vstack(pred), y),
        "static": fit_metrics(np.vstack(stat), y),
    }


TRAINING = FreeRun(window=200, batch=32)
"""The default training of the deadband model: longer windows than the NARX's, fewer to a batch."""


def fit_deadband(
    params: ArmParams,
    train: list[StateRecord],
    validation: list[StateRecord],
    hidden: int = 16,
    training: FreeRun = TRAINING,
    progress: Any = None,
) -> tuple[DeadbandSurrogate, DynamicResult, DeadbandSurrogate]:
    """Train g in free run; returns the best model, its training record and the physics-only model
    (g = 0) it started from."""
    window = training.window
    if window < 1 or training.iterations < 1:
        raise ValueError(f"need window >= 1 and iterations >= 1 (got {window}, {training.iterations})")
    for u, _, _ in train + validation:
        if len(u) < window + 2:
            raise ValueError(f"records must be longer than {window + 2} samples for window={window}")
    feats = np.vstack([features(x[:-1], u[1:]) for u, _, x in train])
    dw = np.vstack([np.diff(x[:, 3:], axis=0) for _, _, x in train])
    span = max(float(np.percentile(np.abs(dw), 95)), 1e-6)
    fx, fy = MapMinMax.fit(feats), MapMinMax(-np.full(3, span), np.full(3, span))
    gx_min, gx_gain = torch.as_tensor(fx.x_min), torch.as_tensor(fx.gain)
    g_gain = float(fy.gain[0])
    net = TanhMLP(9, hidden, 3, seed=training.seed)
    with torch.no_grad():  # start at g = 0: the physics-only model
        net.output_layer.weight.mul_(0.01)
        net.output_layer.bias.zero_()
        start = to_surrogate(net, fx, fy)
        net.output_layer.weight.zero_()
        physics = DeadbandSurrogate.for_params(to_surrogate(net, fx, fy), params)
        net.output_layer.weight.copy_(torch.as_tensor(start.w2))
    ll = params.link_length

    def rollout(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        # x (B, 6), u (B, W, 3) -> phi (B, W, 3): the surrogate's own step, on tensors
        out = []
        for j in range(u.shape[1]):
            phi, w, uj = x[:, :3], x[:, 3:], u[:, j]
            w_f = w + (net((net_inputs(phi, w, uj) - gx_min) * gx_gain - 1.0)) / g_gain
            _, _, phi_n, w_n = deadband_step(phi, w_f, uj, params.backlash, params.joint_limit, params.control_dt)
            x = torch.cat([phi_n, w_n], dim=1)
            out.append(phi_n)
        return torch.stack(out, dim=1)

    def model_now() -> DeadbandSurrogate:
        return DeadbandSurrogate.for_params(to_surrogate(net, fx, fy), params)

    def val_mse(model: DeadbandSurrogate) -> float:
        return deadband_metrics(model, validation)["mse"]

    seqs = [tuple(torch.as_tensor(a) for a in rec) for rec in train]

    def batch_loss(rng: np.random.Generator) -> torch.Tensor:
        x0s, us, ys, phis = [], [], [], []
        for _ in range(training.batch):
            u, y, x = seqs[rng.integers(len(seqs))]
            k = int(rng.integers(0, len(u) - window))
            x0s.append(x[k])
            us.append(u[k + 1 : k + window + 1])
            ys.append(y[k + 1 : k + window + 1])
            phis.append(x[k + 1 : k + window + 1, :3])
        phi_pred = rollout(torch.stack(x0s), torch.stack(us))
        return torch.mean((tip(phi_pred, ll) - torch.stack(ys)) ** 2) + ll**2 * torch.mean(
            (phi_pred - torch.stack(phis)) ** 2
        )

    best_model, res = train_free_run("deadband", net, batch_loss, model_now, val_mse, training, progress)
    return best_model, res, physics
