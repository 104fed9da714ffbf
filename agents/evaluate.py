"""One evaluation loop for every agent: run an episode and collect what the metrics need."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from agents.base import Agent

_RECORDED = (
    "ee_pos",
    "ref_pos",
    "pulley_angles",
    "joint_angles",
    "cable_tension",
    "joint_on_stop",
    "cable_slack",
    "cable_at_slip",
)
"""The info keys an Episode keeps, one entry per step."""


@dataclass
class Episode:
    """Per-step records of one episode (arrays of shape (T, ...))."""

    time: np.ndarray
    ee_pos: np.ndarray
    ref_pos: np.ndarray
    pulley_angles: np.ndarray
    joint_angles: np.ndarray
    cable_tension: np.ndarray
    actions: np.ndarray
    step_ms: np.ndarray
    joint_on_stop: np.ndarray | None = None
    cable_slack: np.ndarray | None = None
    cable_at_slip: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def metrics(self) -> dict[str, float]:
        """The metrics of this episode alone (see ``pooled_metrics``)."""
        return pooled_metrics([self])

    def safety_times(self) -> dict[str, float]:
        """The simulated time (s) spent with any joint on its stop, any cable slack and any cable at
        its slip tension (the info keys ``joint_on_stop``, ``cable_slack``, ``cable_at_slip``), each
        control step counted with its length, step 0 excluded; the keys of flags not recorded are absent."""
        dt = np.diff(self.time)
        return {
            key: float(dt[np.asarray(flags)[1:].any(axis=1)].sum())
            for key, flags in (
                ("time_on_stop_s", self.joint_on_stop),
                ("time_slack_s", self.cable_slack),
                ("time_at_slip_s", self.cable_at_slip),
            )
            if flags is not None
        }


def pooled_metrics(episodes: list[Episode]) -> dict[str, float]:
    """The metrics of one or more episodes pooled over all their steps: the paper's Eq. 3 MSE (m^2,
    mean over steps and both coordinates), RMSE and max error (mm, Euclidean), controller time per
    step (median and 99th percentile, ms), the steps, and the safety times of ``Episode.safety_times``
    averaged over the episodes (s per episode). Step 0 (the start) of each episode is excluded."""
    if not episodes:
        raise ValueError("pooled_metrics needs at least one episode")
    err = np.concatenate([ep.ref_pos[1:] - ep.ee_pos[1:] for ep in episodes])
    dist = np.linalg.norm(err, axis=1)
    step_ms = np.concatenate([ep.step_ms for ep in episodes])
    safety = [ep.safety_times() for ep in episodes]
    return {
        "mse": float(np.mean(err**2)),
        "rmse_mm": float(np.sqrt(np.mean(dist**2)) * 1e3),
        "max_error_mm": float(dist.max() * 1e3),
        "ms_per_step": float(np.median(step_ms)),
        "ms_per_step_p99": float(np.percentile(step_ms, 99)),
        "steps": int(sum(len(ep.actions) for ep in episodes)),
        **{k: float(np.mean([s[k] for s in safety])) for k in safety[0]},
    }


def run_episode(env: gym.Env, agent: Agent, seed: int | None = 0, max_steps: int | None = None) -> Episode:
    """Reset env (with seed) and agent, then step until the episode ends (or max_steps)."""
    obs, info = env.reset(seed=seed)
    agent.reset(env)
    rec: dict[str, list] = {k: [info[k]] for k in _RECORDED}
    rec["time"] = [info["time"]]
    actions, step_ms = [], []
    done = False
    while not done:
        t0 = time.perf_counter()
        action = agent.act(obs, info)
        step_ms.append((time.perf_counter() - t0) * 1e3)
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(np.asarray(action, dtype=float))
        for k in _RECORDED:
            rec[k].append(info[k])
        rec["time"].append(info["time"])
        done = terminated or truncated or (max_steps is not None and len(actions) >= max_steps)
    return Episode(
        time=np.array(rec["time"]),
        ee_pos=np.array(rec["ee_pos"]),
        ref_pos=np.array(rec["ref_pos"]),
        pulley_angles=np.array(rec["pulley_angles"]),
        joint_angles=np.array(rec["joint_angles"]),
        cable_tension=np.array(rec["cable_tension"]),
        actions=np.array(actions),
        step_ms=np.array(step_ms),
        joint_on_stop=np.array(rec["joint_on_stop"], dtype=bool),
        cable_slack=np.array(rec["cable_slack"], dtype=bool),
        cable_at_slip=np.array(rec["cable_at_slip"], dtype=bool),
    )
