"""The leaderboard's figures beside the paper's three panels of each episode (``agents.figures``):
every agent's trajectory on a task, and the RL learning curves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def overlay_figure(episodes: dict[str, dict[str, Any]], task: str, path: Path) -> Path:
    """Every agent's trajectory on one task, against the reference."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 6))
    ref = None
    for i, (agent, ep) in enumerate(sorted(episodes.items())):
        ee = np.asarray(ep["ee_pos"])
        ref = np.asarray(ep["ref_pos"])
        ax.plot(ee[:, 0], ee[:, 1], color=f"C{i % 10}", lw=1, label=agent)
    if ref is not None:
        ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.5, label="reference")
    ax.set(xlabel="x (m)", ylabel="y (m)", title=f"{task}: every agent (first seed)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=7)
    return _save(plt, fig, path)


def learning_curves_figure(curves: dict[str, list[Path]], path: Path, window: int = 10) -> Path | None:
    """Mean tracking error of the training envs against env steps, one line per run: the rows logged
    at one step (one per training env) averaged, then smoothed over ``window`` such steps; one
    colour per agent."""
    curves = {k: [p for p in v if Path(p).exists()] for k, v in curves.items()}
    curves = {k: v for k, v in curves.items() if v}
    if not curves:
        return None
    from agents.rl.train import read_learning_curve

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    drawn = 0
    for i, (agent, paths) in enumerate(sorted(curves.items())):
        for j, p in enumerate(paths):
            columns = read_learning_curve(p)
            if columns["timesteps"].size == 0:
                continue
            steps, at = np.unique(columns["timesteps"], return_inverse=True)
            err = np.bincount(at, weights=columns["mean_error_mm"]) / np.bincount(at)
            w = max(1, min(window, steps.size))
            smooth = np.convolve(err, np.ones(w) / w, mode="valid")
            marker = "o" if smooth.size < 20 else None  # a few episodes only (small budgets): show the points
            ax.plot(
                steps[w - 1 :],
                smooth,
                color=f"C{i % 10}",
                lw=1,
                marker=marker,
                alpha=0.9,
                label=agent if j == 0 else None,
            )
            drawn += 1
    if not drawn:
        plt.close(fig)
        return None  # no row logged (tiny budgets)
    ax.set(
        xlabel="training env steps",
        ylabel="mean tracking error of the training envs (mm)",
        yscale="log",
        title="learning curves (training references, exploration on)",
    )
    ax.legend(loc="best", fontsize=8)
    return _save(plt, fig, path)


def _save(plt, fig, path: Path) -> Path:
    """Lay ``fig`` out, write it to ``path`` (its folder made) and close it."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
