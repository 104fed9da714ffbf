"""The leaderboard's page and figures, drawn from a run's record (``leaderboard.json``) alone.

``render_markdown`` writes leaderboard.md from the record: the protocol, the MSE tables per world,
the normalised scores, the other metrics, the jobs not run, the RL track and its trainings, the
budgets and the figures; ``render_page`` renders the published docs/leaderboard.md from
docs/leaderboard/leaderboard.json (``benchmarks.pages``). ``make_figures`` draws a run's figures
from its stored episodes and learning curves; the figures a dir holds that the leaderboard wrote
are those of its manifest (``FIGURE_MANIFEST``, ``our_figures``), the only ones it ever deletes.
The same record's web page is ``benchmarks.reports.leaderboard_html``.
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.common import ALGOS, RESIDUAL_LEARNERS, RL_MSE_TARGET
from agents.rl.residual import BASE_ROWS, DEFAULT_BASE
from benchmarks.aggregate import FLOOR_AGENT, N_BOOT, REFERENCE_AGENTS, normalised_scores
from benchmarks.jobs import SAFETY_KEYS, VARIANTS, file_safe, job_id
from benchmarks.leaderboard_plan import BUDGETS, TASKS
from cdra_gym.evaluation import EVAL_SEED, TASK_WORLDS
from cdra_gym.paper import TASKS as PAPER_TASKS
from cdra_gym.paper import TRACKING_MSE as PAPER_MSE

MSE_TARGET = RL_MSE_TARGET
"""The RL track's target in m^2: the best RL baseline's worst paper-task mean MSE at most this."""
FIGURE_MANIFEST = ".leaderboard-figures.json"
"""The list of figures the leaderboard wrote into a figures dir (the only ones it deletes there)."""


def figure_files(figs: dict[str, Any]) -> list[str]:
    """The file names of the figures ``make_figures`` wrote."""
    names = [e["file"] for e in figs["episodes"]] + list(figs["overlays"].values())
    return sorted(names + ([figs["curves"]] if figs.get("curves") else []))


def _figure_name_pattern() -> re.Pattern:
    """File names the leaderboard gives its figures (for a figures dir without a manifest)."""
    import agents

    names = "|".join(re.escape(n) for n in agents.names())
    variants, paper, tasks = "|".join(VARIANTS), "|".join(PAPER_TASKS), "|".join(TASKS)
    return re.compile(rf"^(learning_curves|all_({tasks})|({names})(-({variants}))?_({paper}))\.png$")


def our_figures(fig_dir: Path) -> list[str]:
    """The figures in ``fig_dir`` that the leaderboard wrote: those of its manifest, or, in a dir
    from before manifests, the files named as the leaderboard names its figures."""
    try:
        listed = json.loads((fig_dir / FIGURE_MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        pattern = _figure_name_pattern()
        return sorted(p.name for p in fig_dir.glob("*.png") if pattern.match(p.name)) if fig_dir.is_dir() else []
    return sorted(n for n in listed if isinstance(n, str) and Path(n).name == n and not n.startswith("."))


def remove_figures(fig_dir: Path) -> None:
    """Delete the figures (and manifest) the leaderboard wrote into ``fig_dir``, nothing else."""
    for name in our_figures(fig_dir):
        (fig_dir / name).unlink(missing_ok=True)
    (fig_dir / FIGURE_MANIFEST).unlink(missing_ok=True)


def make_figures(out: Path, rows: list[dict], trains: list[dict], fig_dir: Path) -> dict[str, Any]:
    """Per agent and paper task (seed 0): the paper's three panels; per task: every agent
    overlaid; the learning curves of every RL run. Returns the record of what it drew (stored in
    leaderboard.json): ``{"episodes": [{"agent", "task", "file"}], "overlays": {task: file},
    "curves": file or None}``."""
    from agents.figures import episode_figure
    from benchmarks.plots import learning_curves_figure, overlay_figure

    fig_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Any] = {"episodes": [], "overlays": {}, "curves": None}
    by_task: dict[str, dict] = defaultdict(dict)
    for row in rows:
        if row["seed"] != min(r["seed"] for r in rows if r["agent"] == row["agent"]):
            continue
        jid = job_id({"kind": "eval", **row})
        npz = out / "episodes" / f"{jid}.npz"
        if not npz.exists():
            continue
        ep = dict(np.load(npz))
        by_task[row["task"]][row["agent"]] = ep
        if row["task"] in PAPER_TASKS:
            name = f"{file_safe(row['agent'])}_{row['task']}.png"
            title = f"{row['agent']} on {row['task']} (seed {row['seed']}): MSE {row['mse']:.3g} m^2"
            drawn = episode_figure(ep, title, fig_dir / name).name
            figs["episodes"].append({"agent": row["agent"], "task": row["task"], "file": drawn})
    for task, eps in by_task.items():
        figs["overlays"][task] = overlay_figure(eps, task, fig_dir / f"all_{task}.png").name
    curves: dict[str, list[Path]] = defaultdict(list)
    for t in trains:
        if t.get("status") == "ok":
            curves[f"{t['job']['algo']} ({t['job']['env_id']})"].append(Path(t["dir"]) / "learning_curve.csv")
    from agents.rl.policy import shipped_checkpoint

    for algo in ALGOS:
        csv_path = shipped_checkpoint(algo).with_suffix(".curve.csv")
        if csv_path.exists():
            curves[f"{algo} (shipped)"].append(csv_path)
    path = learning_curves_figure(curves, fig_dir / "learning_curves.png")
    figs["curves"] = None if path is None else path.name
    return figs


def _fmt(x: float) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3g}"


def _fmt_s(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.2f}"


def _world_ids(world: str) -> str:
    from cdra_gym.envs.presets import env_id

    return env_id("Rhombus", world).replace("Rhombus", "<Task>")


def _cell(s: dict[str, Any]) -> str:
    if s["n"] == 1:
        return f"{_fmt(s['mean'])} (n=1)"
    return (
        f"{_fmt(s['mean'])} ± {_fmt(s['std'])}; IQM {_fmt(s['iqm'])} [{_fmt(s['ci_low'])}, {_fmt(s['ci_high'])}] "
        f"(n={s['n']})"
    )


def render_page(docs: Path) -> str:
    """docs/leaderboard.md, from docs/leaderboard/leaderboard.json alone."""
    return render_markdown(json.loads((docs / "leaderboard" / "leaderboard.json").read_text()), "leaderboard")


def _merged_lines(meta: dict[str, Any]) -> list[str]:
    """One line per agent whose rows were merged into the board after its run
    (``benchmarks.submit merge``): when, from which revision and by which command they were scored."""
    return [
        f"- Rows of `{m['agent']}` merged {m['date']} (`benchmarks.submit merge`), scored at git "
        f"{m.get('git_revision', '?')}" + (f" by `{m['command']}`" if m.get("command") else "") + "."
        for m in meta.get("merged", [])
    ]


def render_markdown(data: dict, fig_prefix: str) -> str:
    """leaderboard.md from the leaderboard.json data (``fig_prefix``: the figures' dir, relative to the
    page): protocol, the MSE table (its stored aggregates), the other metrics, skipped jobs, figures."""
    meta, rows, figs = data["meta"], data["rows"], data["figures"]
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        cells[(r["agent"], r["task"])].append(r)
    summary = {(c["agent"], c["task"]): c for c in data["cells"] if c["metric"] == "mse"}
    tasks = [t for t in meta["tasks"]]
    agents = [a for a in meta["agents"] if any((a, t) in cells for t in tasks)]
    lines = [
        f"# Leaderboard ({meta['budget']} budget)",
        "",
        "Generated by `benchmarks/leaderboard.py`; do not edit by hand.",
        "",
        (f"- Command: `{meta['command']}`" if meta.get("command") else "- Command: (called from Python)")
        + (f", resumed with `{meta['resumed_with']}`" if meta.get("resumed_with") else ""),
        f"- Budget: `{meta['budget']}`; RL training steps per run: "
        + ", ".join(f"{k} {v:,}" for k, v in meta["train_steps"].items())
        + f"; {meta['seeds']} training seed(s) per RL agent.",
        f"- Run: {meta['date']}, git {meta['git_revision']}, {meta['wall_time_s'] / 60:.1f} min wall"
        + (" over all sessions" if meta.get("resumed_with") else "")
        + "."
        + _revisions_note(meta),
        *_merged_lines(meta),
        "",
        "## Evaluation protocol",
        "",
        "- Deterministic policies (SB3 `predict(deterministic=True)`; the classical agents are deterministic).",
        f"- The same env seed ({EVAL_SEED}) and references for every agent, each in its own action mode (RL policies in "
        "the one they were trained in, the classical agents in `rate` but `ik-bc-accel` in `acceleration`); the paper tasks are fixed references; "
        f"`heldout` is {len(meta['heldout_seeds'])} CDRA-Track-v0 random reference(s) of {meta['heldout_duration']:g} s "
        f"drawn from the fixed seeds {meta['heldout_seeds']} (never the training draws), its metrics pooled over them.",
        "- Metrics from `info` through `cdra_gym.evaluation` (`evaluate_task`): MSE in m^2 as the paper's Eq. 3 (mean over steps and "
        "both coordinates, step 0 excluded); RMSE and max error of the Euclidean error in mm; controller time per step "
        "(median, ms) of `agent.act`; training steps and wall time of the policy.",
        "- A cell is mean ± sample std over training seeds, then the interquartile mean (IQM, the mean of the middle "
        "half: it drops floor(n/4) scores at each end, so it differs from the mean only from n = 4 on) with its 95% "
        f"percentile-bootstrap interval ({N_BOOT} resamples; both from `rliable`), and n, the seeds behind it. "
        "Non-learning agents are deterministic and so run once (n=1, no interval). `sac` etc. are trained at this "
        "budget on CDRA-Track-v0 random references; `sac:rand` on CDRA-Track-Randomized-v0 (random references, a plant "
        "drawn anew every episode), the setting meant for the harder worlds; `sac:world` on the evaluated world's own "
        "random references (CDRA-Track-Horizontal-v0 for the horizontal tasks...; in the paper's and the Randomized "
        "world the very policies of `sac` and `sac:rand`); `sac:task` on the evaluated paper task itself. "
        + (
            "Every RL agent learns the same MDP (the RL track, below); "
            if meta.get("rl_track")
            else "Each RL algorithm was trained with its recipe of the time (agents/rl/checkpoints/recipes.yaml): "
            "each its own action mode and observation transform; "
        )
        + "every agent runs in every world.",
        "- The harder worlds are presets of the same envs (`cdra_gym.envs.presets`, values in docs/presets.md): "
        "`-horizontal` (gravity 0: the links float in the deadband), `-softcable` (soft, lightly damped cables that "
        "ring), `-randomized` (payload, cable stiffness and damping, backlash drawn on every reset: env seed "
        f"{EVAL_SEED} for the paper tasks, {EVAL_SEED} + i for the i-th held-out reference, the same draws for every "
        "agent). The classical agents read the env's ArmParams (nn-mpc: its bounds and estimator gain; on a "
        "randomised env the box, not the draw); ik-pi inverts the nominal model; ik-bc adds the inverse deadband "
        "from the measured link angles, and `ik-bc-accel` is the same law in the RL track's acceleration mode "
        "(through a braking servo, `agents.classical.BrakingServo`), the base of `residual-sac` (SAC's correction "
        "on top of it, scaled to a tenth of the action range and faded below a 5 cm tracking error, in the track's "
        "MDP) as it acts there; `nn-mpc-adaptive` and `ik-bc-adaptive` read none of the drawn parameters and learn "
        "each cable's backlash, the cable stiffness and the payload online (docs/mpc_adaptive.md). In the horizontal "
        "world `nn-mpc` plans on the deadband surrogate "
        "(`agents.nn_mpc.DeadbandMPCAgent`, the world its shipped surrogate was fitted in), elsewhere on the static one.",
    ]
    if meta.get("max_steps"):
        lines.append(f"- Episodes truncated to {meta['max_steps']} steps (test budget): not comparable with the paper.")
    lines += _track_lines(meta)
    lines += ["", "## Tracking MSE (m^2)"]
    for world in dict.fromkeys(TASK_WORLDS.get(t, (t, None))[1] for t in tasks):
        cols = [t for t in tasks if TASK_WORLDS.get(t, (t, None))[1] == world]
        title = "the paper's world" if world is None else f"the {world} world (`{_world_ids(world)}`)"
        lines += ["", f"### In {title}", "", "| agent | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
        for a in agents:
            if not any(cells[(a, t)] for t in cols):
                continue
            lines.append(
                f"| {a} | " + " | ".join(_cell(summary[(a, t)]) if cells[(a, t)] else "-" for t in cols) + " |"
            )
    lines += [
        "",
        f"Paper (its MPC on its own surrogate, not on a physics plant): rhombus {PAPER_MSE['rhombus']:g}, circle {PAPER_MSE['circle']:g} m^2.",
        "",
    ]
    if meta.get("max_steps"):
        lines.append("Target not judged: the episodes were truncated.")
    else:
        lines += _target_lines(cells, agents, meta["budget"])
        lines += _hold_ratio_lines(cells, agents, tasks)
        lines += _residual_lines(cells, agents, tasks)
    lines += ["", *_score_lines(data["cells"], agents, tasks)]
    lines += [
        "",
        "## Other metrics (mean over seeds)",
        "",
        "Safety figures as safe-control-gym reports them, in s per episode (of 20 s on the paper tasks): time with a "
        "joint on its stop, with a cable slack (carrying no force), with a cable at its slip tension "
        "(`info['joint_on_stop']`, `['cable_slack']`, `['cable_at_slip']`).",
        "",
        "| agent | task | n | RMSE (mm) | max error (mm) | ms/step (median) | ms/step (p99) | training steps | "
        "training wall (s) | on stop (s) | slack (s) | at slip (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a in agents:
        for t in tasks:
            rs = cells[(a, t)]
            if not rs:
                continue

            def m(k, rs=rs):
                vals = [r[k] for r in rs if r.get(k) is not None]
                return float(np.mean(vals)) if vals else math.nan

            safety = " | ".join(_fmt_s(m(k)) for k in SAFETY_KEYS)
            lines.append(
                f"| {a} | {t} | {len(rs)} | {m('rmse_mm'):.2f} | {m('max_error_mm'):.1f} | {m('ms_per_step'):.3f} | "
                f"{m('ms_per_step_p99'):.3f} | {int(m('training_steps')):,} | {m('training_wall_time_s'):.0f} | {safety} |"
            )
    if data["skipped"]:
        lines += ["", "## Not run", ""]
        seen = set()
        for s in data["skipped"]:
            key = (s["agent"], s["reason"].splitlines()[0] if s["reason"] else "")
            if key in seen:
                continue
            seen.add(key)
            lines.append(f"- `{s['agent']}`: {s['status']}: {key[1][:300]}")
    lines += _training_lines(data.get("trainings", []))
    lines += [
        "",
        "## Budgets",
        "",
        "| budget | RL seeds | RL training steps per run | held-out references | cost (estimate) | measured |",
        "|---|---|---|---|---|---|",
    ]
    for b in (b for b in BUDGETS.values() if b.name != "tiny"):
        steps = ", ".join(f"{k} {v:,}" for k, v in b.train_steps.items())
        measured = f"this run: {meta['wall_time_s'] / 60:.1f} min wall" if b.name == meta["budget"] else "-"
        lines.append(
            f"| {b.name} | {b.seeds} | {steps} | {len(b.heldout_seeds)} x {b.heldout_duration:g} s | {b.cost} | "
            f"{measured} |"
        )
    lines += ["", "## Figures", ""]
    if figs.get("curves"):
        lines += [
            "Learning curves (the training envs' tracking error, with exploration, averaged over the envs of a run):",
            "",
            f"![learning curves]({fig_prefix}/{figs['curves']})",
            "",
        ]
    for task, name in sorted(figs["overlays"].items()):
        lines += [f"Every agent on {task}:", "", f"![{task}]({fig_prefix}/{name})", ""]
    if figs["episodes"]:
        lines += ["Per agent (the paper's Figs. 9-14: trajectory, x/y error, pulley inputs):", ""]
        for e in sorted(figs["episodes"], key=lambda e: (e["agent"], e["task"])):
            lines.append(f"- [{e['agent']} on {e['task']}]({fig_prefix}/{e['file']})")
    return "\n".join(lines) + "\n"


def _track_lines(meta: dict) -> list[str]:
    """The RL track's MDP, per training env, as the run's recipes gave it."""
    track = meta.get("rl_track") or {}
    if not track:
        return []
    lines = [
        "",
        "## The RL track",
        "",
        "Every RL algorithm learns the same MDP: the registered env with these arguments, inside these public "
        "wrappers (`cdra_gym.wrappers`), and nothing else between the env and the network. The recipes are "
        "rl-baselines3-zoo files, `agents/rl/hyperparams/{ppo,sac,td3}.yml` (`python -m rl_zoo3.train --algo ALGO "
        "--env ID --gym-packages cdra_gym -conf agents/rl/hyperparams/ALGO.yml` trains the same MDP). A policy is "
        "evaluated in its action mode on the task's env inside the same wrappers.",
        "",
        "| training env | env arguments | wrappers |",
        "|---|---|---|",
    ]
    for env_id, mdp in track.items():
        kwargs = ", ".join(f"{k}={v!r}" for k, v in mdp["env_kwargs"].items()) or "-"
        wrappers = ", ".join(f"`{w}`({', '.join(f'{k}={v!r}' for k, v in kw.items())})" for w, kw in mdp["wrappers"])
        if mdp.get("transform"):
            wrappers = (wrappers + ", " if wrappers else "") + "a PolicyTransform (earlier recipe format)"
        lines.append(f"| {env_id} | {kwargs} | {wrappers or '-'} |")
    return lines


def _training_lines(trainings: list[dict]) -> list[str]:
    """Every training run: steps, wall time (every attempt's) and the attempts discarded."""
    if not trainings:
        return []
    lines = [
        "",
        "## Training runs",
        "",
        "Wall time counts every attempt. An interrupted training is never resumed (SB3 does not save the envs' and "
        "the exploration's random state, so a resumed run is not the run it continues): it is trained again from "
        "scratch, and the discarded attempts are listed here.",
        "",
        "| run | steps | wall (s) | discarded attempts |",
        "|---|---|---|---|",
    ]
    for t in trainings:
        gone = "; ".join(f"{r['steps']:,} steps, {r['wall_time_s']:.0f} s" for r in t["restarts"]) or "none"
        lines.append(
            f"| {t['algo']} on {t['env_id']}, seed {t['seed']} | {t['num_timesteps']:,} | {t['wall_time_s']:.0f} | {gone} |"
        )
    return lines


def _score_lines(cells: list[dict], agents: list[str], tasks: list[str]) -> list[str]:
    """The normalised score of every cell (``benchmarks.aggregate.normalised_scores``), a table per world."""
    scores = normalised_scores(cells)
    lines = [
        "## Normalised score",
        "",
        "Where an agent's mean MSE lies between holding still and the best reference controller on each task, on a "
        f"log scale: log(MSE_{FLOOR_AGENT} / MSE) / log(MSE_{FLOOR_AGENT} / MSE_best), with best the lowest mean MSE "
        f"of {', '.join(REFERENCE_AGENTS)} on that task. 0 is `{FLOOR_AGENT}`, 1 the best reference controller, above "
        "1 better than every reference, below 0 worse than holding still; `mean` over the world's tasks. The same "
        "scores, sortable, are in `leaderboard.html`.",
    ]
    for world in dict.fromkeys(TASK_WORLDS.get(t, (t, None))[1] for t in tasks):
        cols = [t for t in tasks if TASK_WORLDS.get(t, (t, None))[1] == world]
        title = "the paper's world" if world is None else f"the {world} world"
        lines += [
            "",
            f"### In {title}",
            "",
            "| agent | " + " | ".join(cols) + " | mean |",
            "|---" * (len(cols) + 2) + "|",
        ]
        for a in agents:
            row = [scores.get((a, t)) for t in cols]
            if all((a, t) not in scores for t in cols):
                continue
            known = [x for x in row if x is not None]
            mean = sum(known) / len(known) if len(known) == len(cols) else None
            lines.append(f"| {a} | " + " | ".join("-" if x is None else f"{x:.2f}" for x in [*row, mean]) + " |")
    return [*lines, ""]


def _revisions_note(meta: dict) -> str:
    """Where --resume reused results of another code revision: how many jobs ran at which."""
    revs = meta.get("job_revisions") or {}
    if not set(revs) - {meta["git_revision"]}:
        return ""
    counts = ", ".join(f"{rev} ({n})" for rev, n in sorted(revs.items(), key=lambda kv: -kv[1]))
    return f" Jobs by the git revision that ran them (--resume reused earlier results): {counts}."


HOLD_RATIO_TARGET = 100.0
"""Target: in every world, the best pure RL agent's mean MSE at least this many times below hold's on every task."""
TRACK_LAW = BASE_ROWS[DEFAULT_BASE]
"""The model-based law acting in the RL track's action mode, shown beside the learners' hold ratio."""


def _hold_ratio_lines(cells: dict, agents: list[str], tasks: list[str]) -> list[str]:
    """Per world, how many times below ``hold``'s mean MSE the best pure RL agent's is, on its worst task."""
    rl = [a for a in agents if a.partition(":")[0] in ALGOS]
    if not rl or "hold" not in agents:
        return []
    out = [
        "",
        f"Target: in every world, the best pure RL agent >= {HOLD_RATIO_TARGET:g}x below `hold`'s mean MSE on every "
        "task (the best RL agent of each task; the world's worst task shown).",
        "",
    ]
    for world in dict.fromkeys(TASK_WORLDS.get(t, (t, None))[1] for t in tasks):
        ratios, law = {}, {}
        for t in (t for t in tasks if TASK_WORLDS.get(t, (t, None))[1] == world):
            means = [np.mean([r["mse"] for r in cells[(a, t)]]) for a in rl if cells[(a, t)]]
            if means and cells[("hold", t)]:
                hold = np.mean([r["mse"] for r in cells[("hold", t)]])
                ratios[t] = hold / min(means)
                if cells.get((TRACK_LAW, t)):
                    law[t] = hold / np.mean([r["mse"] for r in cells[(TRACK_LAW, t)]])
        if ratios:
            worst = min(ratios, key=ratios.get)
            verdict = "met" if ratios[worst] >= HOLD_RATIO_TARGET else "missed"
            name = "the paper's world" if world is None else f"the {world} world"
            beside = ""
            if law:
                lw = min(law, key=law.get)
                beside = f" (`{TRACK_LAW}`, the model-based law acting in the track's mode: {law[lw]:.3g}x on {lw})"
            out.append(f"- In {name}: {ratios[worst]:.3g}x on {worst}: {verdict}{beside}.")
    if any(a == TRACK_LAW for a, _ in cells):
        out.append(
            "- What the track's acceleration limit leaves a controller that knows the plant, limit by limit: "
            "[accel_limit.md](accel_limit.md), from `python -m benchmarks.accel_limit`."
        )
    return out


RESIDUAL_REFERENCE = "nn-mpc"
"""Target: a residual RL agent at or below this agent's mean MSE on the Randomized world's tasks."""


def _residual_lines(cells: dict, agents: list[str], tasks: list[str]) -> list[str]:
    """Per residual learner: its mean MSE against ``nn-mpc``'s on the Randomized world's tasks, and
    the tasks where it is worse than its base controller as it acts under the residual policy
    (``agents.rl.residual.BASE_ROWS``)."""
    res = [a for a in agents if a.partition(":")[0] in RESIDUAL_LEARNERS]
    base = BASE_ROWS[DEFAULT_BASE]
    if not res:
        return []

    def mean(a: str, t: str) -> float | None:
        rows = cells.get((a, t))
        return float(np.mean([r["mse"] for r in rows])) if rows else None

    out = [
        "",
        f"Target: the residual RL agent at or below `{RESIDUAL_REFERENCE}` on the Randomized world's tasks, and never "
        f"worse than its base controller anywhere. The base is `{DEFAULT_BASE}` acting in the RL track's acceleration "
        f"mode, the `{base}` row (the `{DEFAULT_BASE}` row runs in rate mode): a residual policy whose corrections were "
        f"all 0 would score it.",
        "",
    ]
    randomized = [t for t in tasks if TASK_WORLDS.get(t, (t, None))[1] == "Randomized"]
    for a in res:
        pairs = [(t, mean(a, t), mean(RESIDUAL_REFERENCE, t)) for t in randomized]
        pairs = [(t, x, y) for t, x, y in pairs if x is not None and y is not None]
        if pairs:
            ok = all(x <= y for _, x, y in pairs)
            text = ", ".join(f"{t} {x:.3g} against {y:.3g}" for t, x, y in pairs)
            out.append(
                f"- `{a}` against `{RESIDUAL_REFERENCE}` in the Randomized world: {text}: {'met' if ok else 'missed'}."
            )
        against = [(t, mean(a, t), mean(base, t)) for t in tasks]
        against = [(t, x, y) for t, x, y in against if x is not None and y is not None]
        if against:
            worse = [(t, x / y) for t, x, y in against if x > y]
            if worse:
                worst = max(worse, key=lambda w: w[1])
                out.append(
                    f"- `{a}` against its base `{base}`: worse on {len(worse)} of {len(against)} tasks (at worst "
                    f"{worst[1]:.3g}x its MSE, on {worst[0]}): missed."
                )
            else:
                out.append(f"- `{a}` against its base `{base}`: at or below it on all {len(against)} tasks: met.")
    return out


def _target_lines(cells: dict, agents: list[str], budget: str) -> list[str]:
    rl = [a for a in agents if a.partition(":")[0] in ALGOS]
    if not rl:
        return []
    out = [
        f"Target (set for the quick budget; this is the {budget} budget): the best RL baseline at "
        f"MSE <= {MSE_TARGET:g} m^2 on both paper tasks.",
        "",
    ]
    best = None
    for a in rl:
        means = [np.mean([r["mse"] for r in cells[(a, t)]]) for t in PAPER_TASKS if cells[(a, t)]]
        if len(means) == len(PAPER_TASKS):
            worst = max(means)
            verdict = "meets" if worst <= MSE_TARGET else "misses"
            out.append(f"- `{a}`: worst paper-task mean MSE {worst:.3g} m^2: {verdict} the target.")
            if best is None or worst < best[1]:
                best = (a, worst)
    ref = [a for a in agents if a.startswith("nn-mpc") and all(cells[(a, t)] for t in PAPER_TASKS)]
    for a in ref:
        worst = max(np.mean([r["mse"] for r in cells[(a, t)]]) for t in PAPER_TASKS)
        out.append(f"- reference `{a}`: worst paper-task MSE {worst:.3g} m^2.")
    if best is not None:
        out.append(f"- Best RL baseline: `{best[0]}` ({'met' if best[1] <= MSE_TARGET else 'not met'}).")
    out.append(
        "- What the RL track's setting rests on, measured variant by variant before it was one MDP (observation, "
        "action mode, reward, networks): [rl_tuning.md](rl_tuning.md) and, in the acceleration action mode, "
        "[rl_tuning_accel.md](rl_tuning_accel.md), from `python -m agents.rl.sweep`. As one MDP, the track's "
        "20 s training references, their mixed family (on each reset a random curve or a random shape of the "
        "paper's kind, never the rhombus or the circle themselves), SAC's and TD3's 64 envs per training and SAC's "
        "8 gradient steps per step of them on CDRA-Track-v0 were chosen on validation references (env seeds from 2001, never the paper tasks or the held-out references; "
        "the recipe files say what was measured), and amplitude 1.2 with a slip reward term was tried and not "
        "taken: it won on random references and lost on random shapes of the paper's kind, the validation set "
        "that ranks runs as the paper tasks do ([rl_track_tuning.md](rl_track_tuning.md#validation-of-the-recipes)); "
        "rl-zoo's optuna search has been run on CDRA-Track-v0 only, a few trials per algorithm "
        "([rl_track_tuning.md](rl_track_tuning.md)), not in every world, and no trial of it is in the recipes."
    )
    return out
