"""One NN-MPC closed loop on a task, with its metrics and the paper's figures (Figs. 9-14)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.figures import episode_figures
from agents.nn_mpc.controller import MPCConfig, NNMPCAgent
from agents.nn_mpc.plant import surrogate_env
from agents.nn_mpc.qp import TABLE3
from agents.surrogates import load_surrogate
from cdra_gym.envs.presets import env_id
from cdra_gym.evaluation import Episode, run_episode
from cdra_gym.physics import ArmParams
from cdra_gym.provenance import git_revision
from cdra_gym.tasks import TASKS

PLANTS = ("physics", "surrogate")


@dataclass
class RunSpec:
    """One closed loop: what to track, on which plant, with which controller."""

    task: str = "rhombus"
    """rhombus, circle (the paper's) or track (a random CDRA-Track-v0 reference drawn from ``seed``)."""
    plant: str = "physics"
    """physics (the pymunk plant) or surrogate (the network itself, as the paper's Fig. 8)."""
    config: MPCConfig = field(default_factory=MPCConfig)
    """The controller's settings (preset, backend, online update...)."""
    params: dict[str, Any] = field(default_factory=dict)
    """ArmParams overrides of the plant (robustness: payload_mass, cable_stiffness, backlash)."""
    seed: int = 0
    """Env seed (the random reference of task track)."""
    steps: int | None = None
    """Stop after this many steps (None: the whole reference)."""
    action_mode: str = "rate"
    """The env's action mode."""

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {tuple(TASKS)}, got {self.task!r}")
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {PLANTS}, got {self.plant!r}")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"steps must be >= 1 or None, got {self.steps!r}")


def make_env(spec: RunSpec, surrogate: Any) -> gym.Env:
    """The env of a run: the physics env for the task, or the surrogate plant on its reference."""
    params = ArmParams().replace(**spec.params)
    task = TASKS[spec.task]
    if spec.plant == "physics":
        return gym.make(env_id(task.title), params=params, action_mode=spec.action_mode)
    ref = task.reference(params, np.random.default_rng(spec.seed))
    return surrogate_env(surrogate, ref, params=params, action_mode=spec.action_mode)


def run(spec: RunSpec, surrogate: Any = None, static_surrogate: Any = None) -> tuple[dict[str, Any], Episode]:
    """Run one closed loop; returns (metrics, episode). ``surrogate`` None loads the shipped default."""
    agent = NNMPCAgent(surrogate=surrogate, config=spec.config, static_surrogate=static_surrogate)
    if spec.plant == "surrogate" and agent.surrogate is None:
        agent.surrogate = load_surrogate(None, kind="static")
    env = make_env(spec, agent.surrogate)
    ep = run_episode(env, agent, seed=spec.seed, max_steps=spec.steps)
    m = ep.metrics()
    stats = agent.stats()
    metrics = {
        "mse": m["mse"],
        "rmse_mm": m["rmse_mm"],
        "max_error_mm": m["max_error_mm"],
        "step_ms_median": m["ms_per_step"],
        "step_ms_p99": m["ms_per_step_p99"],
        "solver_failures": stats["solver_failures"],
        "steps": m["steps"],
        "max_abs_pulley_rad": float(np.abs(ep.pulley_angles).max()),
        "max_slack_m": stats["max_slack_m"],
        "max_disturbance_m": stats["max_disturbance_m"],
        "disturbance_gain": stats["disturbance_gain"],
        "fallback_step": stats["fallback_step"],
        "task": spec.task,
        "plant": spec.plant,
        "seed": spec.seed,
        "params_overrides": dict(spec.params),
        "config": stats["config"],
        "surrogate": getattr(agent.surrogate, "name", type(agent.surrogate).__name__),
        "git_rev": git_revision(),
    }
    env.close()
    return metrics, ep


def write_outputs(out: Path, metrics: dict[str, Any], ep: Episode, title: str = "") -> None:
    """DIR/metrics.json and the paper's figures: trajectory (Figs. 9, 12), x/y error (10, 13), pulleys (11, 14)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    bounds = {"Table 3's |u| bound": TABLE3.u_max}
    if metrics["config"].get("u_bound") is not None:
        bounds["u_bound"] = metrics["config"]["u_bound"]
    episode_figures(ep, out, title=title, u_bounds=bounds)
