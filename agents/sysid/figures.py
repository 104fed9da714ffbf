"""Figures of a sysid run (the paper's Figs. 3, 4, 6 and 7), drawn from the run's data; its pages are
rendered from its metrics.json by the reports wing (``benchmarks.reports.sysid``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def figures(out: Path, data: Any, best: str, best_model: Any, split: Any, dynamic: dict, replays: dict) -> list[str]:
    """Write the PNGs into ``out`` and return their file names."""
    out.mkdir(parents=True, exist_ok=True)
    names = []
    dt = data.metadata["dt"]
    rec0 = data.record == 0
    t = np.arange(int(rec0.sum())) * dt

    fig, ax = plt.subplots(figsize=(8, 3.2))
    for i, n in enumerate("CBA"):
        ax.plot(t, data.u[rec0, i], lw=1, label=f"pulley {n}")
    ax.set(xlabel="time (s)", ylabel="pulley angle (rad)", title="Input signals (record 0)")
    ax.legend(loc="upper right", fontsize=8)
    names.append(_save(fig, out / "inputs.png"))

    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot(t, data.y[rec0, 0], lw=1, label="x")
    ax.plot(t, data.y[rec0, 1], lw=1, label="y")
    ax.set(xlabel="time (s)", ylabel="end effector (m)", title="Output positions (record 0)")
    ax.legend(loc="upper right", fontsize=8)
    names.append(_save(fig, out / "outputs.png"))

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(data.y[:, 0], data.y[:, 1], ",", alpha=0.5, label="chirp data")
    for name, rep in replays.items():
        ax.plot(rep["reference"][:, 0], rep["reference"][:, 1], lw=1.5, label=name)
    ax.set(xlabel="x (m)", ylabel="y (m)", title="Workspace covered", aspect="equal")
    ax.legend(fontsize=8)
    names.append(_save(fig, out / "workspace.png"))

    pred = best_model.predict(data.u_ident)
    err = pred - data.y_ident
    fig, ax = plt.subplots(figsize=(7, 3.5))
    bins = np.linspace(np.percentile(err, 0.5), np.percentile(err, 99.5), 41)
    for part, idx in split.parts().items():
        ax.hist(err[idx].ravel(), bins=bins, histtype="step", label=part)
    ax.set(xlabel="error = output - target (m)", ylabel="count", title=f"Error histogram, {best}")
    ax.legend(fontsize=8)
    names.append(_save(fig, out / "error_histogram.png"))

    fig, axes = plt.subplots(2, 2, figsize=(7, 7))
    parts = {**split.parts(), "all": np.arange(len(pred))}
    for ax, (part, idx) in zip(axes.ravel(), parts.items(), strict=True):
        tt, oo = data.y_ident[idx].ravel(), pred[idx].ravel()
        r = np.corrcoef(tt, oo)[0, 1]
        ax.plot(tt, oo, ".", ms=1, alpha=0.4)
        lim = [min(tt.min(), oo.min()), max(tt.max(), oo.max())]
        ax.plot(lim, lim, "k--", lw=0.8)
        ax.set(title=f"{part}: R = {r:.8f}", xlabel="target (m)", ylabel="output (m)")
    fig.suptitle(f"Regression, {best}")
    names.append(_save(fig, out / "regression.png"))

    tr = np.arange(len(dynamic["trace_plant"])) * dt
    curves = [
        (dynamic["trace_plant"], "k", 1.2, "plant"),
        (dynamic["trace_static"], "-", 1, "static"),
        (dynamic["trace_dynamic"], "--", 1, "dynamic, free run"),
    ]
    names.append(_traces(out / "free_run.png", tr, curves, "Held-out record: plant and surrogates"))

    if replays:
        fig, axes = plt.subplots(1, len(replays), figsize=(5 * len(replays), 4.5), squeeze=False)
        for ax, (name, rep) in zip(axes[0], replays.items(), strict=True):
            ax.plot(rep["reference"][:, 0], rep["reference"][:, 1], "k:", lw=1, label="reference")
            ax.plot(rep["plant"][:, 0], rep["plant"][:, 1], "k", lw=1.2, label="plant")
            ax.plot(rep["static"][:, 0], rep["static"][:, 1], lw=1, label="static")
            ax.plot(rep["dynamic"][:, 0], rep["dynamic"][:, 1], "--", lw=1, label="dynamic")
            ax.set(title=f"{name}, open loop", xlabel="x (m)", ylabel="y (m)", aspect="equal")
            ax.legend(fontsize=8)
        names.append(_save(fig, out / "replay.png"))

    if "deadband" in dynamic:
        tr = np.arange(1, len(dynamic["deadband_plant"]) + 1) * dt
        curves = [
            (dynamic["deadband_plant"], "k", 1.2, "plant"),
            (dynamic["deadband_static"], "-", 1, "static"),
            (dynamic["deadband"], "--", 1, "deadband model, free run"),
        ]
        if "chain" in dynamic:
            curves.append((dynamic["chain"], ":", 1.5, "chain model, free run"))
        title = "Held-out record from rest: plant, static map and the state-space models"
        names.append(_traces(out / "free_run_deadband.png", tr, curves, title))
    return names


def _traces(path: Path, t: np.ndarray, curves: list[tuple[np.ndarray, str, float, str]], title: str) -> str:
    """x over y against time ``t``, one line per (trace (T, 2), format, line width, label) of ``curves``."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, c in enumerate("xy"):
        for trace, fmt, lw, label in curves:
            axes[i].plot(t, trace[:, i], fmt, lw=lw, label=label)
        axes[i].set_ylabel(f"{c} (m)")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(title)
    return _save(fig, path)


def predictability_figure(out: Path, pred: dict, dt: float) -> str:
    """predictability.png from a run's ``metrics["predictability"]``: left, the plant's own replays
    with input noise, their mean departure from the records over time; right, the dynamic model's
    free run from the measured state against the static map, by horizon."""
    out.mkdir(parents=True, exist_ok=True)
    has_curve = bool(pred.get("horizon_curve"))
    fig, axes = plt.subplots(1, 2 if has_curve else 1, figsize=(11 if has_curve else 6, 4), squeeze=False)
    ax = axes[0, 0]
    static_rms = float(np.sqrt(pred["static_on_test_records"]["mse"]))
    for level in pred["levels"]:
        if level["eps"] > 0:
            d = np.asarray(level["mean_departure_m"])
            ax.semilogy(
                np.arange(1, len(d) + 1) * pred["curve_every"] * dt,
                np.maximum(d, 1e-9),
                lw=1,
                label=f"input noise {level['eps']:g} rad",
            )
    ax.axhline(static_rms, color="k", ls="--", lw=1, label="static map's RMS error (held-out records)")
    ax.set(
        xlabel="time from rest (s)", ylabel="mean |replay - record| (m)", title="The plant replayed with noisy inputs"
    )
    ax.legend(fontsize=8)
    if has_curve:
        ax = axes[0, 1]
        hz = np.array([c["horizon"] for c in pred["horizon_curve"]]) * dt
        model = [c["model"]["mse"] for c in pred["horizon_curve"]]
        static = np.array([c["static"]["mse"] for c in pred["horizon_curve"]])
        ax.loglog(hz, model, "o-", label="deadband model, free run from the measured state")
        if pred.get("horizon_curve_chain"):
            hc = np.array([c["horizon"] for c in pred["horizon_curve_chain"]]) * dt
            ax.loglog(hc, [c["model"]["mse"] for c in pred["horizon_curve_chain"]], "^-", label="chain model, same")
        ax.loglog(hz, static, "s-", label="static map, same samples")
        ax.loglog(hz, static / 5, "k:", lw=1, label="static / 5")
        ax.set(xlabel="horizon (s)", ylabel="MSE (m^2)", title="Free run by horizon (held-out records)")
        ax.legend(fontsize=8)
    return _save(fig, out / "predictability.png")


def _save(fig: plt.Figure, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path.name
