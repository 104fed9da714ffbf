"""The adaptive NN-MPC measured on the physics plant: the Randomized world's leaderboard
tasks, random references on CDRA-Track-Randomized-v0, fixed plants at the corners of the
Randomized box, the estimates' error over time, the other worlds, and the time per step.

Every section writes its own JSON under ``--out`` (default docs/mpc/adaptive/), so sections can run
in separate processes and be re-run alone; ``--render-only`` rebuilds docs/mpc_adaptive.md and the
figure from those files (``render_page(docs)`` is the page).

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
from agents.nn_mpc.adaptive import AdaptiveBacklashAgent, WorldAdaptiveAgent
from agents.nn_mpc.estimator import ESTIMATED_FIELDS
from benchmarks.pages import replace_text
from cdra_gym.envs.presets import WORLDS
from cdra_gym.evaluation import SUITES, heldout_references, run_episode, run_task, task_env_id
from cdra_gym.physics import ArmParams
from cdra_gym.provenance import git_revision

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
OUT = DOCS / "mpc" / "adaptive"
SECTIONS = ("randomized", "track", "corners", "worlds", "speed")
BOX = dict(WORLDS["Randomized"].randomize)
TARGET_TASK = 1e-4
"""Target: MSE (m^2) on the rhombus and the circle in the Randomized world, for every draw."""
STRETCH_TASK = 1e-5
TARGET_HELDOUT = 2e-4
"""Target: MSE (m^2) on every held-out random reference."""
TARGET_MS = 5.0
"""Target: median controller time per step, ms."""
BACKLASH_TOL = 0.10
"""Target: backlash within 10% ..."""
BACKLASH_FLOOR = 0.005
"""... or within 5 mrad where 10% of it is less (a backlash of 0 has no relative error)."""
PAYLOAD_TOL = 0.05
"""Target: payload within 0.05 kg ..."""
CONVERGE_S = 5.0
"""... within 5 s of motion."""
WORLD_TARGETS = {
    "rhombus": 1e-5,
    "circle": 5e-6,
    "rhombus-horizontal": 1e-4,
    "circle-horizontal": 1e-4,
    "rhombus-softcable": 1e-4,
    "circle-softcable": 1e-4,
}
"""The other worlds' targets (docs/mpc.md: the paper tasks' issue targets, the horizontal world's,
and the robustness sweep's 1e-4 floor for the soft cable)."""
CORNER_PICK: set[int] | None = None
"""Corners this process measures (``--corners``; None: all of the budget's)."""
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
        "nn-mpc-adaptive (measured shift)": lambda: WorldAdaptiveAgent(shift="measured", prior=prior),
        "nn-mpc-adaptive (no shift)": lambda: WorldAdaptiveAgent(shift="none", prior=prior),
        "ik-bc": lambda: agents.make("ik-bc"),
        "ik-bc-adaptive": lambda: AdaptiveBacklashAgent(prior=prior),
    }


AGENT_NOTES = {
    "nn-mpc": "today's default: the static surrogate shifted by the nominal ArmParams (reads the env's draw for its bounds only)",
    "nn-mpc-adaptive": "the NN-MPC with the surrogate's input shift from the online estimate (agents.nn_mpc.adaptive)",
    "nn-mpc-adaptive (measured shift)": "the same, the shift from the measured deflection itself (no parameters)",
    "nn-mpc-adaptive (no shift)": "the same controller blind to the plant: no shift, the estimator only sets the disturbance gain",
    "ik-bc": "inverse kinematics behind the inverse deadband, its take-up measured step by step",
    "ik-bc-adaptive": "ik-bc with each cable's take-up from the same online estimate",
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
            "nn-mpc-adaptive": ("rhombus", "circle", "heldout"),
            "ik-bc-adaptive": ("rhombus",),
        },
        world_tasks=(
            "rhombus",
            "circle",
            "heldout",
            "rhombus-horizontal",
            "circle-horizontal",
            "heldout-horizontal",
            "rhombus-softcable",
            "circle-softcable",
            "heldout-softcable",
        ),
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
            "stiffness_ratio": float(k[at] / truth["cable_stiffness"]),
        },
        "final": {
            "backlash": b[-1].tolist(),
            "payload_mass": float(m[-1]),
            "cable_stiffness": float(k[-1]),
            "cable_damping": float(c[-1]),
        },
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
        "plant": _truth(base.params),
    }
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
    factories = _agent_factories(PAPER_PRIOR)
    suite = SUITES[b.suite]
    ref = heldout_references(suite.heldout_seeds[:1], suite.heldout_duration)[0]
    out: dict[str, Any] = {}
    picked = corners(b.corners)
    for i, corner in enumerate(picked):
        if CORNER_PICK is not None and i not in CORNER_PICK:
            continue
        for name, tasks in b.corner_tasks.items():
            for task in tasks:
                kw: dict[str, Any] = {"params": corner}
                env_id = task_env_id(task)
                if task == "heldout":
                    kw["reference"] = ref
                rec = _run(factories[name](), env_id, 0, b.max_steps, **kw)
                out[f"{i}|{task}|{name}"] = rec
                _log(f"corner {i} {corner} {task} {name}: {rec['mse']:.3g}")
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


# ----------------------------------------------------------------------------- rendering
def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def _prov(d: dict[str, Any]) -> str:
    """A section's budget, git revision and date, as the page states them."""
    return f"budget `{d['budget']['name']}`, git {d['git_revision'][:12]}, {d['date']}"


def _load(out: Path) -> dict[str, Any]:
    """Each section's JSON; a section measured in parts (``--tag``: ``corners-a.json``, ...) merged."""
    data: dict[str, Any] = {}
    for s in SECTIONS:
        parts = sorted(out.glob(f"{s}.json")) + sorted(out.glob(f"{s}-*.json"))
        for path in parts:
            d = json.loads(path.read_text())
            part = {
                "file": path.name,
                "git_revision": d["git_revision"],
                "date": d["date"],
                "wall_time_s": d["wall_time_s"],
            }
            part["rows"] = len(d["results"])
            if s not in data:
                d["parts"] = [part]
                data[s] = d
            else:
                data[s]["results"].update(d["results"])  # a later part's rows replace an earlier one's
                data[s]["parts"].append(part)
        if s in data and s == "corners":
            res = data[s]["results"]
            data[s]["results"] = dict(sorted(res.items(), key=lambda kv: int(kv[0].split("|")[0])))
    return data


def _leaderboard(docs: Path) -> dict[tuple[str, str], float]:
    path = docs / "leaderboard" / "leaderboard.json"
    if not path.exists():
        return {}
    rows = json.loads(path.read_text())["rows"]
    return {(r["agent"], r["task"]): r["mse"] for r in rows if r.get("seed", 0) == 0}


def make_figure(out: Path) -> Path | None:
    """The estimates' error over time (corners and Track-Randomized episodes of nn-mpc-adaptive)."""
    data = _load(out)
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


def render(data: dict[str, Any], board: dict[tuple[str, str], float], rel: str) -> str:
    """The page from the sections' JSON (``data``: section -> its file), the published board's
    figures (``board``) and the results dir relative to docs/ (``rel``)."""
    lines = [
        "# The adaptive NN-MPC: learning the plant it is on",
        "",
        "Generated by `python -m benchmarks.mpc_adaptive` from the JSON files in "
        f"`{rel}/` (one per section; `--render-only` rebuilds this page); do not edit by hand.",
        "",
        "In the Randomized world every reset draws a payload (0-0.5 kg), a cable stiffness (1e3-1e5 N m/rad, "
        "log-uniform), a cable damping (10-1e3 N m s/rad, log-uniform) and a backlash (0-pi/2 rad). "
        "`nn-mpc-adaptive` (`agents.nn_mpc.adaptive`) reads none of them from the env: it knows the arm's "
        "geometry, limits and gravity, and `CableEstimator` (`agents.nn_mpc.estimator`) learns each cable's "
        "backlash, the cable stiffness and damping and the payload from the measured pulley and link angles "
        "while the arm tracks (least squares on the elasto-backlash law's static balance, with a prior). "
        "The NN-MPC keeps the static surrogate fitted on the paper's plant and evaluates it at the pulley "
        "angles shifted by the difference between the take-up the estimated plant needs to hold the measured "
        "pose and the take-up of the fitted plant.",
        "",
        "The agents:",
        "",
    ]
    for name, note in AGENT_NOTES.items():
        lines.append(f"- `{name}`: {note}")
    lines.append("")
    lines += _summary(data)
    if "randomized" in data:
        d = data["randomized"]
        res = d["results"]
        lines += [
            "## The Randomized world's leaderboard tasks",
            "",
            f"`cdra_gym.evaluation.run_task`, the board's protocol (env seed 0; held-out references of suite "
            f"`{d['budget']['suite']}`, reference i on env seed i, so each meets its own plant); budget "
            f"`{d['budget']['name']}`, git {d['git_revision'][:12]}, {d['date']}. Targets: "
            f"{_fmt(TARGET_TASK)} m^2 on the rhombus and the circle (stretch {_fmt(STRETCH_TASK)}), "
            f"{_fmt(TARGET_HELDOUT)} on every held-out reference. `board` is the published leaderboard's MSE. "
            "The ms/step columns of this page were measured while the sections ran side by side on 2 CPUs shared "
            "with other work: the time-per-step section, with the agents in lockstep, is the comparison.",
            "",
            "| agent | task | MSE (m^2) | target | board | max error (mm) | per held-out reference | ms/step median | on stop (s) | slack (s) | at slip (s) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for key, r in res.items():
            task, name = key.split("|")
            heldout = task.startswith("heldout")
            per = r.get("per_reference")
            if heldout:
                ok = per is not None and all(x <= TARGET_HELDOUT for x in per)
            else:
                ok = r["mse"] <= TARGET_TASK
            verdict = "met" if ok else "missed"
            lines.append(
                f"| {name} | {task} | {_fmt(r['mse'])} | {verdict} | {_fmt(board.get((name, task)))} | "
                f"{r['max_error_mm']:.1f} | {', '.join(_fmt(x) for x in per) if per else '-'} | "
                f"{r['ms_per_step']:.2f} | {_fmt(r.get('time_on_stop_s'))} | {_fmt(r.get('time_slack_s'))} | "
                f"{_fmt(r.get('time_at_slip_s'))} |"
            )
        lines.append("")
    if "track" in data:
        d = data["track"]
        lines += [
            "## CDRA-Track-Randomized-v0",
            "",
            f"Seeds {', '.join(str(s) for s in d['budget']['track_seeds'])}: each a new plant and a new random "
            f"reference ({_prov(d)}). `safeguard`: the step at which the agent's "
            "safeguard took over, if it did.",
            "",
            "| seed | plant (payload kg, k N m/rad, c N m s/rad, backlash rad) | agent | MSE (m^2) | max error (mm) | safeguard |",
            "|---|---|---|---|---|---|",
        ]
        for key, r in d["results"].items():
            seed, name = key.split("|")
            p = r["plant"]
            plant = (
                f"{p['payload_mass']:.2f}, {p['cable_stiffness']:.3g}, {p['cable_damping']:.3g}, {p['backlash']:.3f}"
            )
            fb = "-" if r.get("fallback_step") is None else f"step {r['fallback_step']}"
            lines.append(f"| {seed} | {plant} | {name} | {_fmt(r['mse'])} | {r['max_error_mm']:.1f} | {fb} |")
        lines.append("")
    if "corners" in data:
        d = data["corners"]
        res = d["results"]
        lines += [
            "## Fixed plants at the corners of the box",
            "",
            "Each corner's plant fixed (`params=`), env seed 0; `heldout` is the first held-out reference "
            f"({_prov(d)}). Target as above: {_fmt(TARGET_TASK)} m^2 on the paper tasks, "
            f"{_fmt(TARGET_HELDOUT)} on the reference.",
            "",
        ]
        names = list(d["budget"]["corner_tasks"])
        cols = [(n, t) for n in names for t in d["budget"]["corner_tasks"][n]]
        lines.append(
            "| corner | payload (kg) | k (N m/rad) | c (N m s/rad) | backlash (rad) | "
            + " | ".join(f"{n} {t}" for n, t in cols)
            + " |"
        )
        lines.append("|---" * (5 + len(cols)) + "|")
        worst: dict[tuple[str, str], float] = {}
        for i in sorted({int(k.split("|")[0]) for k in res}):
            first = next(r for k, r in res.items() if k.split("|")[0] == str(i))
            p = first["plant"]
            cells = []
            for n, t in cols:
                r = res.get(f"{i}|{t}|{n}")
                if r is None:
                    cells.append("-")
                    continue
                worst[(n, t)] = max(worst.get((n, t), 0.0), r["mse"])
                cells.append(_fmt(r["mse"]))
            lines.append(
                f"| {i} | {p['payload_mass']:g} | {p['cable_stiffness']:g} | {p['cable_damping']:g} | "
                f"{p['backlash']:.3g} | " + " | ".join(cells) + " |"
            )
        lines += ["", "Worst corner per column:", ""]
        for (n, t), w in worst.items():
            target = TARGET_HELDOUT if t == "heldout" else TARGET_TASK
            lines.append(f"- {n}, {t}: {_fmt(w)} ({'met' if w <= target else 'missed'}: target {_fmt(target)})")
        lines.append("")
        lines += _estimate_section(data, rel)
    if "worlds" in data:
        d = data["worlds"]
        lines += [
            "## The other worlds",
            "",
            "`nn-mpc-adaptive` on the paper's world, Horizontal and SoftCable (where gravity is 0 it runs the "
            "deadband NN-MPC, as `nn-mpc` does), beside the published board's `nn-mpc`; targets from docs/mpc.md "
            f"(the paper tasks' issue targets, the horizontal world's, the robustness sweep's floor 1e-4 for the "
            f"soft cable); {_prov(d)}.",
            "",
            "| task | nn-mpc-adaptive MSE | board nn-mpc MSE | target | verdict | max error (mm) | ms/step median |",
            "|---|---|---|---|---|---|---|",
        ]
        for task, r in d["results"].items():
            target = WORLD_TARGETS.get(task)
            ref = board.get(("nn-mpc", task))
            if target is not None:
                verdict = "met" if r["mse"] <= target else "missed"
            else:
                verdict = "no worse" if ref is not None and r["mse"] <= 1.1 * ref else "worse" if ref else "-"
            lines.append(
                f"| {task} | {_fmt(r['mse'])} | {_fmt(ref)} | {_fmt(target)} | {verdict} | "
                f"{r['max_error_mm']:.1f} | {r['ms_per_step']:.2f} |"
            )
        lines.append("")
    if "speed" in data:
        d = data["speed"]
        res = d["results"]
        lines += [
            "## Time per step",
            "",
            f"The agents in lockstep on copies of each Randomized paper task, {res['steps']} steps, alternating "
            f"step by step (load average {res['load_average']:.1f} at the start on this machine's 2 CPUs; single "
            f"runs, noisy; {_prov(d)}). Target: median <= {TARGET_MS:g} ms.",
            "",
            "| task | agent | median ms | p99 ms | max ms |",
            "|---|---|---|---|---|",
        ]
        for key, r in res.items():
            if "|" not in key:
                continue
            task, name = key.split("|")
            lines.append(f"| {task} | {name} | {r['median_ms']:.2f} | {r['p99_ms']:.2f} | {r['max_ms']:.1f} |")
        lines.append("")
    lines += [
        "## Provenance",
        "",
        "Each file of the results dir: the git revision whose code measured it, the date and wall time "
        "(a later part's rows replace an earlier one's of the same key).",
        "",
        "| file | rows | git | date | wall time (s) |",
        "|---|---|---|---|---|",
    ]
    for sec in data.values():
        for part in sec.get("parts", []):
            lines.append(
                f"| `{part['file']}` | {part['rows']} | {part['git_revision'][:12]} | {part['date']} | "
                f"{part['wall_time_s']:.0f} |"
            )
    lines.append("")
    return "\n".join(lines)


def _worst(data: dict[str, Any], agent: str, heldout: bool) -> tuple[float, str] | None:
    """The worst MSE of ``agent`` over every Randomized plant this page measured (the leaderboard
    tasks, Track-Randomized, the corners): the paper tasks (``heldout`` False) or each random
    reference (True), with where it was."""
    found: list[tuple[float, str]] = []
    for key, r in data.get("randomized", {}).get("results", {}).items():
        task, name = key.split("|")
        if name != agent or task.startswith("heldout") != heldout:
            continue
        found += (
            [(x, f"{task} reference {i}") for i, x in enumerate(r["per_reference"])] if heldout else [(r["mse"], task)]
        )
    if heldout:
        for key, r in data.get("track", {}).get("results", {}).items():
            seed, name = key.split("|")
            if name == agent:
                found.append((r["mse"], f"Track-Randomized seed {seed}"))
    for key, r in data.get("corners", {}).get("results", {}).items():
        i, task, name = key.split("|")
        if name == agent and (task == "heldout") == heldout:
            found.append((r["mse"], f"corner {i} {task}"))
    return max(found) if found else None


def _summary(data: dict[str, Any]) -> list[str]:
    """The targets against the worst case of each agent, from the sections' data."""
    rows = []
    for agent in ("nn-mpc", "nn-mpc-adaptive", "ik-bc", "ik-bc-adaptive"):
        paper, ref = _worst(data, agent, False), _worst(data, agent, True)
        if paper is None and ref is None:
            continue

        def cell(w: tuple[float, str] | None, target: float) -> str:
            if w is None:
                return "-"
            return f"{_fmt(w[0])} ({w[1]}; {'met' if w[0] <= target else 'missed'})"

        rows.append(f"| {agent} | {cell(paper, TARGET_TASK)} | {cell(ref, TARGET_HELDOUT)} |")
    if not rows:
        return []
    return [
        "## Against the targets",
        "",
        f"The worst MSE over every Randomized plant measured below (the leaderboard tasks, the Track-Randomized "
        f"seeds, the 16 corners; an agent is scored where it ran): targets {_fmt(TARGET_TASK)} m^2 on the "
        f"paper tasks and {_fmt(TARGET_HELDOUT)} on each random reference, for every draw.",
        "",
        "| agent | worst paper task | worst random reference |",
        "|---|---|---|",
        *rows,
        "",
    ]


def _estimate_section(data: dict[str, Any], rel: str) -> list[str]:
    res = data["corners"]["results"]
    rows = [(k, r) for k, r in res.items() if k.endswith("|nn-mpc-adaptive") and r.get("estimates")]
    if not rows:
        return []
    lines = [
        "## The estimates",
        "",
        f"nn-mpc-adaptive's estimates at the corners, against the plant's values. Targets: backlash within "
        f"{BACKLASH_TOL:.0%} (or {BACKLASH_FLOOR * 1e3:g} mrad where that is less) and payload within "
        f"{PAYLOAD_TOL:g} kg within {CONVERGE_S:g} s of motion. `settled`: the time from which the error stays within "
        "the tolerance to the episode's end (`never`: it does not). The payload shows in the deflection only "
        "through its stretch of the cables, m g L / k: 0.05 kg stretches a k = 1e5 N m/rad cable by 6e-6 rad, "
        "below what the regression resolves, so at the stiff corners the payload is not identifiable from "
        "these measurements (nor does it move the arm there).",
        "",
        f"![estimate errors over time]({rel}/estimates.png)",
        "",
        "| corner | task | k (N m/rad) | payload (kg) | backlash error at 5 s (rad) | settled (s) | payload error at 5 s (kg) | settled (s) | k estimate / k at 5 s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    counts = {"b": [0, 0], "m_soft": [0, 0], "m_stiff": [0, 0]}
    for key, r in rows:
        i, task, _ = key.split("|")
        e = r["estimates"]
        p = r["plant"]

        def s(x: float | None) -> str:
            return "never" if x is None else f"{x:.2f}"

        lines.append(
            f"| {i} | {task} | {p['cable_stiffness']:g} | {p['payload_mass']:g} | {_fmt(e['at_5s']['backlash_error'])} | "
            f"{s(e['backlash_settled_s'])} | {_fmt(e['at_5s']['payload_error'])} | {s(e['payload_settled_s'])} | "
            f"{e['at_5s']['stiffness_ratio']:.3g} |"
        )
        counts["b"][1] += 1
        counts["b"][0] += e["backlash_settled_s"] is not None and e["backlash_settled_s"] <= CONVERGE_S
        key_m = "m_soft" if p["cable_stiffness"] < 1e4 else "m_stiff"
        counts[key_m][1] += 1
        counts[key_m][0] += e["payload_settled_s"] is not None and e["payload_settled_s"] <= CONVERGE_S
    lines += [
        "",
        f"Backlash settled within {CONVERGE_S:g} s in {counts['b'][0]} of {counts['b'][1]} runs; payload in "
        f"{counts['m_soft'][0]} of {counts['m_soft'][1]} runs on the soft cable (k = 1e3) and "
        f"{counts['m_stiff'][0]} of {counts['m_stiff'][1]} on the stiff one (k = 1e5). The damping enters the "
        "regression through the deflection's rate and is reported, not scored: in these tasks the links move "
        "with their pulleys and the damper's force hardly shows.",
        "",
    ]
    return lines


def render_page(docs: Path) -> str:
    """docs/mpc_adaptive.md from the JSON files in docs/mpc/adaptive/ alone."""
    return render(_load(docs / "mpc" / "adaptive"), _leaderboard(docs), "mpc/adaptive")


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
    replace_text(page, render(_load(args.out), _leaderboard(page.parent), rel))


if __name__ == "__main__":
    main()
