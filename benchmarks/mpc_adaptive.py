"""The adaptive NN-MPC measured on the physics plant: the Randomized world's leaderboard
tasks, random references on CDRA-Track-Randomized-v0, fixed plants at the corners of the
Randomized box, the estimates' error over time, the same corners on a finer plant step (where the
plant's cable follows the continuous law the estimator assumes), the other worlds, and the time per
step.

Every section writes its own JSON under ``--out`` (default docs/mpc/adaptive/), so sections can run
in separate processes and be re-run alone; ``--render-only`` rebuilds docs/mpc_adaptive.md and the
figure from those files (the page is ``benchmarks.reports.mpc_adaptive.render_page(docs)``).

    python -m benchmarks.mpc_adaptive [--budget full|tiny] [--sections randomized,track,...]
        [--out docs/mpc/adaptive] [--page docs/mpc_adaptive.md] [--render-only]

The agents never read the env's parameters (``agents.nn_mpc.adaptive``); this script does, to
score the estimates.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import agents
import cdra_gym
from agents.nn_mpc.adaptive import AdaptiveBacklashAgent, make_adaptive
from agents.nn_mpc.estimator import ESTIMATED_FIELDS
from benchmarks.pages import replace_text
from benchmarks.reports.mpc_adaptive import (
    BACKLASH_FLOOR,
    BACKLASH_TOL,
    CONVERGE_S,
    PAYLOAD_TOL,
    SECTIONS,
    load_sections,
    read_leaderboard,
    render,
)
from cdra_gym.envs.presets import WORLDS
from cdra_gym.evaluation import SUITES, heldout_references, run_episode, run_task, task_env_id
from cdra_gym.physics import ArmParams
from cdra_gym.provenance import git_revision
from cdra_gym.tasks import EVALUATION_TASKS, HELDOUT

EVALUATED = tuple(EVALUATION_TASKS)
"""The tasks of a world an agent is scored on: the paper's two and the held-out references."""

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
OUT = DOCS / "mpc" / "adaptive"
BOX = dict(WORLDS["Randomized"].randomize)
CORNER_PICK: set[int] | None = None
"""Corners this process measures (``--corners``; None: all of the budget's)."""
FINE_SUBSTEPS = 20
"""pymunk steps per control step of the corners_fine section's plants (``ArmParams.substeps``; at
least what the cable needs, ``ArmParams.pymunk_steps``): fine enough for the heavily damped
corners' cable torque to follow the continuous elasto-backlash law far closer than at the default
2 steps (``cable_law_residual``; the figures on docs/mpc_adaptive.md)."""
ESTIMATE_EVERY = 10
"""Steps between the stored estimates (50 ms)."""


PAPER_PRIOR = {f: getattr(ArmParams(), f) for f in ESTIMATED_FIELDS}
"""The adaptive agents' prior at the corners of the box: the paper's plant (Table 1), so that a
fixed corner's configured values, which they would otherwise take as their prior, stay unknown."""


def _agent_factories(prior: dict[str, float] | None = None) -> dict[str, Callable[[], Any]]:
    """The agents by label; ``prior`` goes to the adaptive ones (``known_params``)."""
    return {
        "nn-mpc": lambda: agents.make("nn-mpc"),
        "nn-mpc-adaptive": lambda: agents.make("nn-mpc-adaptive", prior=prior),
        "nn-mpc-adaptive (measured shift)": lambda: make_adaptive(shift="measured", prior=prior),
        "nn-mpc-adaptive (no shift)": lambda: make_adaptive(shift="none", prior=prior),
        "ik-bc": lambda: agents.make("ik-bc"),
        "ik-bc-adaptive": lambda: AdaptiveBacklashAgent(prior=prior),
    }


@dataclass(frozen=True)
class Budget:
    """How much each section runs."""

    name: str
    suite: str
    """The held-out references' suite (``cdra_gym.evaluation.SUITES``)."""
    max_steps: int | None
    """Cap on every episode (None: to its end)."""
    randomized_agents: tuple[str, ...]
    track_seeds: tuple[int, ...]
    track_agents: tuple[str, ...]
    corners: int | None
    """How many corners of the box (None: all 16)."""
    corner_tasks: dict[str, tuple[str, ...]]
    """Agent -> the tasks it runs at every corner (rhombus, circle, heldout: the first held-out reference)."""
    fine_corner_tasks: dict[str, tuple[str, ...]]
    """Agent -> its tasks at every corner on the plant stepped with ``FINE_SUBSTEPS`` (corners_fine)."""
    world_tasks: tuple[str, ...]
    speed_steps: int


BUDGETS = {
    "full": Budget(
        name="full",
        suite="quick",
        max_steps=None,
        randomized_agents=("nn-mpc", "nn-mpc-adaptive", "nn-mpc-adaptive (measured shift)", "ik-bc", "ik-bc-adaptive"),
        track_seeds=tuple(range(5)),
        track_agents=("nn-mpc", "nn-mpc-adaptive", "ik-bc-adaptive"),
        corners=None,
        corner_tasks={
            "nn-mpc-adaptive": EVALUATED,
            "ik-bc-adaptive": ("rhombus",),
        },
        fine_corner_tasks={"nn-mpc-adaptive": EVALUATED},
        world_tasks=tuple(f"{t}{w}" for w in ("", "-horizontal", "-softcable") for t in EVALUATED),
        speed_steps=1000,
    ),
    "tiny": Budget(
        name="tiny",
        suite="tiny",
        max_steps=40,
        randomized_agents=("nn-mpc", "nn-mpc-adaptive", "ik-bc-adaptive"),
        track_seeds=(0,),
        track_agents=("nn-mpc-adaptive",),
        corners=2,
        corner_tasks={"nn-mpc-adaptive": ("rhombus",), "ik-bc-adaptive": ("rhombus",)},
        fine_corner_tasks={"nn-mpc-adaptive": ("rhombus",)},
        world_tasks=("rhombus", "rhombus-horizontal"),
        speed_steps=20,
    ),
}


# ----------------------------------------------------------------------------- helpers
def corners(n: int | None = None) -> list[dict[str, float]]:
    """The corners of the Randomized world's box (payload, stiffness, damping, backlash), the first n."""
    out = [dict(zip(BOX, c, strict=True)) for c in itertools.product(*((b[0], b[1]) for b in BOX.values()))]
    return out if n is None else out[:n]


def _estimator_of(agent: Any) -> Any:
    active = getattr(agent, "active", agent)
    return getattr(active, "estimator", None)


def _estimate_errors(history: list[dict[str, Any]], truth: dict[str, float], dt: float) -> dict[str, Any]:
    """The estimates' error over time against the plant's true values, every ESTIMATE_EVERY steps,
    and the time from which each stays within the tolerance of the targets."""
    if not history:
        return {}
    b = np.array([h["backlash"] for h in history])
    m = np.array([h["payload_mass"] for h in history])
    k = np.array([h["cable_stiffness"] for h in history])
    c = np.array([h["cable_damping"] for h in history])
    m_sd = np.array([h.get("payload_sd", np.inf) for h in history])
    b_err = np.abs(b - truth["backlash"]).max(axis=1)
    b_tol = max(BACKLASH_TOL * truth["backlash"], BACKLASH_FLOOR)
    m_err = np.abs(m - truth["payload_mass"])
    k_err = np.abs(np.log(k / truth["cable_stiffness"]))

    def settle(err: np.ndarray, tol: float) -> float | None:
        bad = np.nonzero(err > tol)[0]
        if len(bad) == 0:
            return 0.0
        return None if bad[-1] == len(err) - 1 else float((bad[-1] + 1) * dt)

    idx = np.arange(0, len(history), ESTIMATE_EVERY)
    at = min(int(CONVERGE_S / dt), len(history) - 1)
    return {
        "t": (idx * dt).tolist(),
        "backlash_error": b_err[idx].tolist(),
        "backlash_tol": b_tol,
        "payload_error": m_err[idx].tolist(),
        "stiffness_log_error": k_err[idx].tolist(),
        "backlash_settled_s": settle(b_err, b_tol),
        "payload_settled_s": settle(m_err, PAYLOAD_TOL),
        "at_5s": {
            "backlash_error": float(b_err[at]),
            "payload_error": float(m_err[at]),
            "payload_sd": float(m_sd[at]),
            "stiffness_ratio": float(k[at] / truth["cable_stiffness"]),
        },
        "final": {
            "backlash": b[-1].tolist(),
            "payload_mass": float(m[-1]),
            "cable_stiffness": float(k[-1]),
            "cable_damping": float(c[-1]),
        },
    }


def cable_law_residual(ep: Any, p: ArmParams) -> dict[str, float]:
    """How closely the plant's cable torques follow the continuous elasto-backlash law at the
    control step (docs/physics.md): each step's reported torque (``cable_tension`` times the pulley
    radius) against the law's torque at the step's end, k e + c de/dt with de/dt the backward
    difference of the deflection, over the steps where the cable pulled on the same side at both ends
    of the step, below the slip cap. The median absolute difference (N m) and the median absolute
    torque; the estimator's law is this one, so a plant that departs from it by a few percent of the
    load biases what the estimator finds."""
    d = np.cumsum(ep.joint_angles, axis=1) - ep.pulley_angles  # deflection, link minus pulley
    tau = ep.cable_tension * p.pulley_radius
    side = np.where(d >= 0, 1.0, -1.0)
    pen = side * d - p.backlash / 2  # penetration beyond the deadband's edge on the deflected side
    rate = np.diff(d, axis=0) / p.control_dt
    law = -side[1:] * (p.cable_stiffness * pen[1:] + p.cable_damping * side[1:] * rate)
    cap = p.cable_max_tension * p.pulley_radius
    ok = (pen[1:] > 0) & (pen[:-1] > 0) & (side[1:] == side[:-1]) & (np.abs(law) < cap) & (-side[1:] * law > 0)
    ok &= np.abs(tau[1:]) > 0
    if not ok.any():
        return {"median_abs_n_m": float("nan"), "median_torque_n_m": float("nan"), "steps": 0}
    return {
        "median_abs_n_m": float(np.median(np.abs(tau[1:] - law)[ok])),
        "median_torque_n_m": float(np.median(np.abs(tau[1:])[ok])),
        "steps": int(ok.sum()),
    }


def _truth(p: Any) -> dict[str, float]:
    return {f: float(getattr(p, f)) for f in ("payload_mass", "cable_stiffness", "cable_damping", "backlash")}


def _episode_record(ep: Any, agent: Any, env: gym.Env, with_estimates: bool) -> dict[str, Any]:
    m = ep.metrics()
    base = env.unwrapped
    rec: dict[str, Any] = {
        "mse": m["mse"],
        "max_error_mm": m["max_error_mm"],
        "ms_per_step": m["ms_per_step"],
        "ms_per_step_p99": m["ms_per_step_p99"],
        "steps": m["steps"],
        "time_on_stop_s": m.get("time_on_stop_s"),
        "time_slack_s": m.get("time_slack_s"),
        "time_at_slip_s": m.get("time_at_slip_s"),
        "plant": {**_truth(base.params), "pymunk_steps": base.params.pymunk_steps},
    }
    rec["cable_law_residual"] = cable_law_residual(ep, base.params)
    stats = agent.stats() if hasattr(agent, "stats") else {}
    rec["fallback_step"] = stats.get("fallback_step")
    est = _estimator_of(agent)
    if with_estimates and est is not None:
        hist = [h.to_dict() for h in est.history]
        rec["estimates"] = _estimate_errors(hist, rec["plant"], base.params.control_dt)
    return rec


def _run(agent: Any, env_id: str, seed: int, max_steps: int | None, **env_kwargs: Any) -> dict[str, Any]:
    env = gym.make(env_id, **env_kwargs)
    try:
        ep = run_episode(env, agent, seed=seed, max_steps=max_steps)
        return _episode_record(ep, agent, env, with_estimates=True)
    finally:
        env.close()


def _log(msg: str) -> None:
    print(time.strftime("%H:%M:%S"), msg, flush=True)


# ----------------------------------------------------------------------------- sections
def measure_randomized(b: Budget) -> dict[str, Any]:
    """Every agent on the Randomized world's leaderboard tasks (``cdra_gym.evaluation.run_task``:
    the board's protocol, env seed 0, the suite's held-out references)."""
    factories = _agent_factories()
    out: dict[str, Any] = {}
    for name in b.randomized_agents:
        for task in ("rhombus-randomized", "circle-randomized", "heldout-randomized"):
            agent = factories[name]()
            metrics, eps = run_task(agent, task, suite=b.suite, max_steps=b.max_steps)
            row = {k: metrics[k] for k in ("mse", "max_error_mm", "ms_per_step", "ms_per_step_p99", "steps")}
            row.update({k: metrics.get(k) for k in ("time_on_stop_s", "time_slack_s", "time_at_slip_s")})
            if metrics.get("per_reference"):
                row["per_reference"] = [r["mse"] for r in metrics["per_reference"]]
            out[f"{task}|{name}"] = row
            _log(f"randomized {task} {name}: {row['mse']:.3g}")
    return out


def measure_track(b: Budget) -> dict[str, Any]:
    """CDRA-Track-Randomized-v0, seeds: a new plant and a new random reference each."""
    factories = _agent_factories()
    out: dict[str, Any] = {}
    for name in b.track_agents:
        for seed in b.track_seeds:
            rec = _run(factories[name](), "CDRA-Track-Randomized-v0", seed, b.max_steps)
            out[f"{seed}|{name}"] = rec
            _log(f"track {seed} {name}: {rec['mse']:.3g}")
    return out


def measure_corners(b: Budget) -> dict[str, Any]:
    """Fixed plants at the corners of the Randomized box: the paper tasks and the first held-out
    reference, each agent with its tasks (``Budget.corner_tasks``), the adaptive ones from the
    paper's plant as their prior (``PAPER_PRIOR``)."""
    return _corner_runs(b, b.corner_tasks, {}, "corner")


def measure_corners_fine(b: Budget) -> dict[str, Any]:
    """The corners again on plants stepped with ``FINE_SUBSTEPS`` pymunk steps per control step:
    what the estimator finds where the plant's cable follows the continuous law it assumes."""
    return _corner_runs(b, b.fine_corner_tasks, {"substeps": FINE_SUBSTEPS}, "corner (fine step)")


def _corner_runs(
    b: Budget, corner_tasks: dict[str, tuple[str, ...]], extra: dict[str, Any], label: str
) -> dict[str, Any]:
    factories = _agent_factories(PAPER_PRIOR)
    suite = SUITES[b.suite]
    ref = heldout_references(suite.heldout_seeds[:1], suite.heldout_duration)[0]
    out: dict[str, Any] = {}
    picked = corners(b.corners)
    for i, corner in enumerate(picked):
        if CORNER_PICK is not None and i not in CORNER_PICK:
            continue
        for name, tasks in corner_tasks.items():
            for task in tasks:
                kw: dict[str, Any] = {"params": {**corner, **extra}}
                env_id = task_env_id(task)
                if task == HELDOUT:
                    kw["reference"] = ref
                rec = _run(factories[name](), env_id, 0, b.max_steps, **kw)
                out[f"{i}|{task}|{name}"] = rec
                _log(f"{label} {i} {corner} {task} {name}: {rec['mse']:.3g}")
    return out


def measure_worlds(b: Budget) -> dict[str, Any]:
    """nn-mpc-adaptive on the other worlds' leaderboard tasks (the paper's, Horizontal, SoftCable)."""
    out: dict[str, Any] = {}
    for task in b.world_tasks:
        metrics, _ = run_task(agents.make("nn-mpc-adaptive"), task, suite=b.suite, max_steps=b.max_steps)
        row = {k: metrics[k] for k in ("mse", "max_error_mm", "ms_per_step", "ms_per_step_p99", "steps")}
        out[task] = row
        _log(f"worlds {task}: {row['mse']:.3g}")
    return out


def measure_speed(b: Budget) -> dict[str, Any]:
    """nn-mpc and nn-mpc-adaptive in lockstep on two copies of each Randomized paper task (env seed
    0), alternating step by step so that both see the same load: the ``act`` time."""
    import os

    out: dict[str, Any] = {"load_average": os.getloadavg()[0], "steps": b.speed_steps}
    for task in ("rhombus-randomized", "circle-randomized"):
        names = ("nn-mpc", "nn-mpc-adaptive", "ik-bc-adaptive")
        factories = _agent_factories()
        envs = [gym.make(task_env_id(task)) for _ in names]
        ags = [factories[n]() for n in names]
        state = []
        for env, ag in zip(envs, ags, strict=True):
            obs, info = env.reset(seed=0)
            ag.reset(env)
            state.append([obs, info])
        ms: list[list[float]] = [[] for _ in names]
        for _ in range(b.speed_steps):
            for j, (env, ag) in enumerate(zip(envs, ags, strict=True)):
                t0 = time.perf_counter()
                a = ag.act(*state[j])
                ms[j].append((time.perf_counter() - t0) * 1e3)
                obs, _, term, trunc, info = env.step(a)
                state[j] = [obs, info]
        for n, m in zip(names, ms, strict=True):
            arr = np.array(m)
            out[f"{task}|{n}"] = {
                "median_ms": float(np.median(arr)),
                "p99_ms": float(np.percentile(arr, 99)),
                "max_ms": float(arr.max()),
            }
        _log(f"speed {task}: " + ", ".join(f"{n} {out[f'{task}|{n}']['median_ms']:.2f}" for n in names))
    return out


MEASURES = {
    "randomized": measure_randomized,
    "track": measure_track,
    "corners": measure_corners,
    "corners_fine": measure_corners_fine,
    "worlds": measure_worlds,
    "speed": measure_speed,
}


def measure(section: str, budget: Budget) -> dict[str, Any]:
    """One section's results with its provenance."""
    t0 = time.time()
    revision = git_revision()  # the code that runs, before any later commit
    results = MEASURES[section](budget)
    return {
        "section": section,
        "budget": asdict(budget),
        "git_revision": revision,
        "cdra_gym": cdra_gym.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "wall_time_s": time.time() - t0,
        "results": results,
    }


# ----------------------------------------------------------------------------- figure
def make_figure(out: Path) -> Path | None:
    """The estimates' error over time (corners and Track-Randomized episodes of nn-mpc-adaptive)."""
    data = load_sections(out)
    runs = []
    for sec in ("corners", "track"):
        for key, rec in data.get(sec, {}).get("results", {}).items():
            if key.endswith("|nn-mpc-adaptive") and rec.get("estimates") and (sec == "track" or "|rhombus|" in key):
                runs.append((sec, key, rec))
    if not runs:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for sec, _key, rec in runs:
        e = rec["estimates"]
        t = np.array(e["t"])
        style = {"lw": 0.8, "alpha": 0.8, "color": "tab:blue" if sec == "corners" else "tab:orange"}
        axes[0].semilogy(t, np.maximum(e["backlash_error"], 1e-6), **style)
        axes[1].plot(t, e["payload_error"], **style)
        axes[2].semilogy(t, np.maximum(np.exp(e["stiffness_log_error"]) - 1, 1e-4), **style)
    axes[0].set_title("backlash: largest error over the cables (rad)")
    axes[1].set_title("payload: error (kg)")
    axes[2].set_title("cable stiffness: relative error")
    axes[1].axhline(PAYLOAD_TOL, color="k", lw=0.8, ls="--")
    for ax in axes:
        ax.axvline(CONVERGE_S, color="k", lw=0.8, ls=":")
        ax.set_xlabel("t (s)")
    fig.suptitle("nn-mpc-adaptive: estimate errors (blue: rhombus at the 16 corners; orange: CDRA-Track-Randomized-v0)")
    fig.tight_layout()
    path = out / "estimates.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", choices=sorted(BUDGETS), default="full", help="how much each section runs")
    parser.add_argument(
        "--sections", default=",".join(SECTIONS), help=f"comma-separated sections to measure, of {', '.join(SECTIONS)}"
    )
    parser.add_argument("--out", type=Path, default=OUT, help="directory for the sections' JSON and the figure")
    parser.add_argument(
        "--page",
        type=Path,
        default=None,
        help="where to write the page (default: docs/mpc_adaptive.md for the default --out)",
    )
    parser.add_argument("--render-only", action="store_true", help="rebuild the figure and the page from the JSON")
    parser.add_argument(
        "--agents",
        default=None,
        help="comma-separated agents of the randomized and track sections (default: the budget's)",
    )
    parser.add_argument("--world-tasks", default=None, help="comma-separated tasks of the worlds section")
    parser.add_argument("--corners", default=None, help="corners to measure, e.g. 0-7 (default: all of the budget's)")
    parser.add_argument(
        "--tag", default="", help="suffix of the sections' file names (SECTION-TAG.json), to run parts in parallel"
    )
    args = parser.parse_args(argv)
    sections = [s for s in args.sections.split(",") if s]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        parser.error(f"unknown sections {bad}; valid: {', '.join(SECTIONS)}")
    global CORNER_PICK
    if args.corners:
        lo, _, hi = args.corners.partition("-")
        if not (lo.isdigit() and (hi.isdigit() or not hi)) or int(hi or lo) < int(lo):
            parser.error(f"--corners must be N or N-M with 0 <= N <= M, got {args.corners!r}")
        CORNER_PICK = set(range(int(lo), int(hi or lo) + 1))
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} is a file, not a directory")
    if args.render_only and not any(args.out.glob("*.json")):
        parser.error(f"--render-only: no results stored in {args.out}")
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.render_only:
        budget = BUDGETS[args.budget]
        if args.agents:
            picked = tuple(a for a in args.agents.split(",") if a)
            unknown = [a for a in picked if a not in _agent_factories()]
            if unknown:
                parser.error(f"unknown agents {unknown}; valid: {', '.join(_agent_factories())}")
            budget = replace(budget, randomized_agents=picked, track_agents=picked)
        if args.world_tasks:
            budget = replace(budget, world_tasks=tuple(t for t in args.world_tasks.split(",") if t))
        for section in sections:
            data = measure(section, budget)
            name = f"{section}-{args.tag}.json" if args.tag else f"{section}.json"
            replace_text(args.out / name, json.dumps(data, indent=1) + "\n")
    make_figure(args.out)
    default_out = args.out.resolve() == OUT.resolve()
    page = args.page or (DOCS / "mpc_adaptive.md" if default_out else args.out / "mpc_adaptive.md")
    rel = Path(os.path.relpath(args.out.resolve(), page.parent.resolve())).as_posix()
    # the board beside the page (docs/leaderboard/leaderboard.json), as render_page reads it
    replace_text(page, render(load_sections(args.out), read_leaderboard(page.parent), rel))


if __name__ == "__main__":
    main()
