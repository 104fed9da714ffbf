"""The paper's figures of one episode (Figs. 9-14): the trajectory against the reference (Figs. 9,
12), the x and y error over time (Figs. 10, 13) and the pulley inputs over time (Figs. 11, 14).

``draw_episode`` draws the three panels; ``episode_figure`` puts them side by side in one file (the
leaderboard), ``episode_figures`` writes one file per panel (``python -m agents.nn_mpc``). An
episode is an ``cdra_gym.evaluation.Episode`` or a mapping with the same arrays (a stored ``.npz``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

PANELS = ("trajectory", "error", "pulleys")
"""The three panels, in order; ``episode_figures`` names its files after them."""


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _arrays(episode: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(time, end effector, reference, pulley angles) of an Episode or a mapping of arrays."""
    get = episode.__getitem__ if isinstance(episode, Mapping) else lambda k: getattr(episode, k)
    return tuple(np.asarray(get(k)) for k in ("time", "ee_pos", "ref_pos", "pulley_angles"))


def draw_episode(axes: Sequence[Any], episode: Any, u_bounds: Mapping[str, float] | None = None) -> None:
    """The three panels on three matplotlib axes; ``u_bounds`` (label -> rad) adds +-bound lines to
    the pulley panel."""
    t, ee, ref, pulley = _arrays(episode)
    ax = axes[0]
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference")
    ax.plot(ee[:, 0], ee[:, 1], "C0", lw=1.2, label="end effector")
    ax.set(xlabel="x (m)", ylabel="y (m)", title="trajectory")
    ax.set_aspect("equal", adjustable="datalim")
    ax = axes[1]
    err = (ref - ee) * 1e3
    ax.plot(t, err[:, 0], lw=0.8, label="x error")
    ax.plot(t, err[:, 1], lw=0.8, label="y error")
    ax.set(xlabel="time (s)", ylabel="error (mm)", title="position error (reference - end effector)")
    ax = axes[2]
    for i, name in enumerate("CBA"):
        ax.plot(t, pulley[:, i], lw=0.8, label=f"pulley {name}")
    for j, (label, bound) in enumerate((u_bounds or {}).items()):
        style = {"color": "grey" if j == 0 else "k", "ls": ":", "lw": 0.8}
        ax.axhline(bound, **style)
        ax.axhline(-bound, label=label, **style)
    ax.set(xlabel="time (s)", ylabel="angle (rad)", title="pulley inputs")
    for ax in axes:
        ax.legend(loc="best", fontsize=7)


def episode_figure(episode: Any, title: str, path: Path, u_bounds: Mapping[str, float] | None = None) -> Path:
    """The three panels side by side in one figure at ``path``."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    draw_episode(axes, episode, u_bounds)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def episode_figures(
    episode: Any, out: Path, title: str = "", u_bounds: Mapping[str, float] | None = None
) -> list[Path]:
    """One figure per panel, ``out/{trajectory,error,pulleys}.png``; ``title`` heads the trajectory."""
    plt = _plt()
    figs, axes = zip(
        *(plt.subplots(figsize=(5, 5) if name == "trajectory" else (7, 3)) for name in PANELS), strict=True
    )
    draw_episode(axes, episode, u_bounds)
    if title:
        axes[0].set_title(title)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fig, name in zip(figs, PANELS, strict=True):
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=110)
        plt.close(fig)
        paths.append(out / f"{name}.png")
    return paths
