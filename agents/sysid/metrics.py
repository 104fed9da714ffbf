"""Table 2's columns: MSE +- std, R and R^2, computed as MATLAB's nftool reports them."""

from __future__ import annotations

import numpy as np


def fit_metrics(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Metrics of predictions against targets, both (N, 2) in m.

    * ``mse`` (m^2): mean of the squared error over samples and both coordinates (MATLAB ``mse`` on
      an N x 2 error);
    * ``mse_std`` (m^2): standard deviation of those squared errors;
    * ``r``: correlation of all outputs against all targets, flattened (``plotregression``'s R, as
      nftool reports it); ``r2`` = r^2 (the paper's CI_s column);
    * ``r_x``, ``r_y``: the same per coordinate; ``rmse`` (m) and ``max_abs`` (m) for reading.
    """
    pred = np.asarray(pred, dtype=float)
    target = np.asarray(target, dtype=float)
    if pred.shape != target.shape or pred.ndim != 2 or pred.shape[0] < 2:
        raise ValueError(f"pred and target must be equal (N, d) arrays with N >= 2, got {pred.shape}, {target.shape}")
    sq = (pred - target) ** 2
    r = float(np.corrcoef(pred.ravel(), target.ravel())[0, 1])
    out = {
        "mse": float(sq.mean()),
        "mse_std": float(sq.std()),
        "r": r,
        "r2": r * r,
        "rmse": float(np.sqrt(sq.mean())),
        "max_abs": float(np.sqrt(sq).max()),
        "n": int(pred.shape[0]),
    }
    for i, name in enumerate("xy"[: pred.shape[1]]):
        out[f"r_{name}"] = float(np.corrcoef(pred[:, i], target[:, i])[0, 1])
    return out


DEFAULT_HORIZON = 20
"""Steps ahead from the measured state over which the state-space surrogates are scored
(``test_horizon`` in a run's metrics): 0.1 s at the 5 ms step, the prediction horizon Np of the
deadband NN-MPC (``agents.nn_mpc.deadband`` plans over it)."""
