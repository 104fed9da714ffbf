"""The RL pages, rendered from their stored records alone: docs/rl_track_tuning.md from the tuning
studies (``python -m agents.rl.tune`` stores them) and docs/rl_tuning.md, docs/rl_tuning_accel.md from
the sweeps' records (``python -m agents.rl.sweep``)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from agents.rl.common import RL_MSE_TARGET, load_config
from agents.rl.tune import best_trial

VALIDATION_FILE = "validation.jsonl"
"""The rows of ``python -m agents.rl.validate`` stored beside the studies."""
BOARD_FILE = "board_runs.jsonl"
"""The leaderboard's rows of the validated runs (agent, algorithm, training env and seed, each
board's own): what the validation is meant to predict."""


def render_page(docs: Path) -> str:
    """docs/rl_track_tuning.md from every study and the validation rows stored in docs/rl_track_tuning/."""
    store = docs / "rl_track_tuning"
    return render_studies(store) + render_validation(store / VALIDATION_FILE, store / BOARD_FILE)


def _recipe_key(row: dict[str, Any]) -> str:
    """What the run of a validation row was trained with, as one line (seed and run aside)."""
    env = ", ".join(f"{k}={v!r}" for k, v in sorted(row["training_env_kwargs"].items()))
    hp = row["training_hyperparams"]
    net = (hp.get("policy_kwargs") or {}).get("net_arch")
    return (
        f"{row['algo']} on {row['training_env_id']}, {row['training_steps']:,} steps; {env}"
        + (f"; net_arch={net}" if net is not None else "")
        + "".join(f"; {k}={v!r} (recipe {r!r})" for k, v, r in _off_recipe(row["algo"], row["training_env_id"], hp))
    )


def _off_recipe(algo: str, env_id: str, hp: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """The SB3 settings of a run that differ from today's recipe of ``algo`` on ``env_id`` (its
    network aside): (key, the run's value, the recipe's)."""
    try:
        recipe = load_config(algo, env_id).hyperparams
    except ValueError:
        return []
    return [(k, v, recipe.get(k)) for k, v in sorted(hp.items()) if k != "policy_kwargs" and recipe.get(k) != v]


def _env_key(kwargs: dict[str, Any]) -> str:
    return json.dumps(kwargs, sort_keys=True)


SHAPES_DESIGNED_ON = "sac"
"""The board agent whose runs the shapes family was designed on (its correlation is in-sample)."""


def render_prediction(rows: list[dict[str, Any]], board: list[dict[str, Any]]) -> list[str]:
    """How well each validation set ranks the runs as the leaderboard's tasks do: Spearman's rank
    correlation, over the runs found in both, between a run's validation MSE and its board MSE;
    the runs of ``SHAPES_DESIGNED_ON`` apart from the others'."""
    from scipy.stats import spearmanr

    def run_key(algo: str, env_id: str, kwargs: dict[str, Any], seed: int) -> tuple[str, str, str, int]:
        return (algo, env_id, _env_key(kwargs), int(seed))

    # a board trains its runs at its own revision: a run is (its key, that revision)
    on_board: dict[tuple[str, str, str, int], dict[str, dict[str, Any]]] = {}
    for b in board:
        key = run_key(b["algo"], b["training_env_id"], b["training_env_kwargs"], b["seed"])
        run = on_board.setdefault(key, {}).setdefault(b["board_git_revision"], {"agent": b["agent"]})
        run[b["task"]] = b["mse"]
    tasks = sorted({b["task"] for b in board}, key=["rhombus", "circle", "heldout"].index)
    sets: dict[tuple[float, int, float, bool], list[tuple[float, dict[str, Any]]]] = {}
    for r in rows:
        by_revision = on_board.get(
            run_key(r["algo"], r["training_env_id"], r["training_env_kwargs"], r["training_seed"]), {}
        )
        revision = r.get("training_git_revision")
        if revision is not None:
            found = by_revision.get(revision)
        else:  # a row of an older validation, without its training's revision: only where one board fits
            found = next(iter(by_revision.values())) if len(by_revision) == 1 else None
        if found is not None:
            amplitude = math.inf if r.get("amplitude") is None else float(r["amplitude"])
            outside = found["agent"] != SHAPES_DESIGNED_ON
            sets.setdefault((amplitude, int(r["episodes"]), float(r["duration"]), outside), []).append(
                (r["mse"], found)
            )
    revisions = ", ".join(sorted({f"`{b['board_git_revision'][:8]}` ({b['board_date']})" for b in board}))
    out = [
        "",
        "### Which validation predicts the leaderboard",
        "",
        f"Spearman's rank correlation between a run's validation MSE and its MSE on each task of the {board[0]['budget']} "
        f"leaderboard that ran it (boards of git {revisions}; rows in [rl_track_tuning/{BOARD_FILE}]"
        f"(rl_track_tuning/{BOARD_FILE})), over the runs validated here that a board ran (a board's run of seed s "
        "is the training of seed s validated here if it trained at the same git revision: training is deterministic, "
        "and a board's model was found byte for byte the validated run's; a row stored without its training's revision "
        "is paired only where a single board ran that recipe and seed). 1: the validation ranks the runs as the task does; 0: not at all; below 0: "
        f"the other way round. The shapes were added once the random references had been seen to rank the "
        f"`{SHAPES_DESIGNED_ON}` runs against the board: on those runs their correlation is in-sample; on the other "
        "agents' runs (other algorithms, the randomised plant's trainings) it is a check out of sample.",
        "",
        "| validation references | references per run | runs of | n runs | " + " | ".join(tasks) + " |",
        "|---|---|---|---|" + "---|" * len(tasks),
    ]
    for (amplitude, episodes, duration, outside), pairs in sorted(sets.items()):
        cells = []
        for t in tasks:
            xs = [v for v, b in pairs if t in b]
            ys = [b[t] for v, b in pairs if t in b]
            cells.append(f"{spearmanr(xs, ys).statistic:.2f}" if len(xs) >= 3 else "n/a")
        label = "shapes" if math.isinf(amplitude) else f"random, amplitude {amplitude:g}"
        agents = ", ".join(f"`{a}`" for a in sorted({b["agent"] for _, b in pairs}))
        sample = "" if not math.isinf(amplitude) else " (out of sample)" if outside else " (in-sample)"
        out.append(
            f"| {label} | {episodes} x {duration:g} s | {agents}{sample} | {len(pairs)} | " + " | ".join(cells) + " |"
        )
    return out


def render_validation(path: Path, board_path: Path | None = None) -> str:
    """The validation section: every recipe's runs on the validation references, by amplitude
    (empty when no row is stored), and, with the board's rows of the same runs (``board_path``),
    how well each validation set predicts the board."""
    from agents.rl.validate import read_rows

    rows = [r for r in read_rows(path) if "training_env_kwargs" in r]
    if not rows:
        return ""
    lines = [
        "",
        "## Validation of the recipes",
        "",
        f"Measured by `python -m agents.rl.validate --algo ALGO RUN... --amplitude 1.0 1.2 --out docs/{path.parent.name}/"
        f"{path.name}` on runs of `python -m agents.rl.train`, rows stored in [{path.parent.name}/{path.name}]"
        f"({path.parent.name}/{path.name}). Each run acts deterministically on validation references (random "
        "references of env seeds from 2001: no training draw, no held-out reference of the leaderboard, no "
        "paper task), at two amplitudes: 1.0 spans the joint range, 1.2 dwells on the joint stops a fifth of "
        "the time, as the paper's rhombus reaches them; `shapes` (`--family shapes`) are random polygons and "
        "ellipses of the paper's kind from its start point (`cdra_gym.envs.references.random_shape`, env seeds "
        "from 2001 too), of which the paper's rhombus and circle are two draws that never come. A cell is the mean over the training seeds of each "
        "run's pooled MSE (m^2) over its references, with the runs' range, the n of seeds and the mean time "
        "per reference with a cable at its slip force (a cable past it lets its pulley wind on, and the "
        "offset it leaves between pulley and link stays). The paper tasks are not among these references: "
        "how the same runs do there is on the leaderboard, and it need not agree (the random references did "
        "not predict it: the shapes are meant to). A recipe whose env arguments say `family='shapes'` or "
        "`'mixed'` trained on shapes of the same kind (`CDRA-Track-v0`'s family argument), drawn from its own "
        "training seeds: its validation shapes are of its training family, never among its training draws.",
        "",
        "| recipe | amplitude | references per run | n seeds | mean MSE | range | seeds: MSE | slip (s per reference) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    groups: dict[tuple[str, float, int, float], list[dict[str, Any]]] = {}
    for r in rows:
        # the shapes family has no amplitude: its rows sort after the random references'
        amplitude = math.inf if r.get("amplitude") is None else float(r["amplitude"])
        groups.setdefault((_recipe_key(r), amplitude, int(r["episodes"]), float(r["duration"])), []).append(r)
    for (recipe, amplitude, episodes, duration), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: (r["training_seed"] is None, r["training_seed"] or 0))
        mses = [r["mse"] for r in rs]
        seeds = ", ".join(f"{r['training_seed']}: {r['mse']:.2g}" for r in rs)
        slip = sum(r["time_at_slip_s"] for r in rs) / len(rs)
        lines.append(
            f"| {recipe} | {'shapes' if math.isinf(amplitude) else f'{amplitude:g}'} | {episodes} x {duration:g} s | {len(rs)} | {sum(mses) / len(mses):.2g} | "
            f"{min(mses):.2g} to {max(mses):.2g} | {seeds} | {slip:.2f} |"
        )
    if board_path is not None and board_path.exists():
        board = read_rows(board_path)
        if board:
            lines += render_prediction(rows, board)
    return "\n".join(lines) + "\n"


def render_studies(store: Path) -> str:
    """The tuning page from every study record (``*.json``) in ``store``."""
    lines = [
        "# RL track: hyperparameter search",
        "",
        "Generated by `python -m agents.rl.tune`; do not edit by hand. Each study is rl-baselines3-zoo's own "
        "optuna search (`rl_zoo3.train -optimize`: its samplers, TPE, the median pruner) over the RL track's recipe "
        "(`agents/rl/hyperparams/`), each trial trained for the study's env steps and scored by rl-zoo's mean "
        "evaluation return on fresh, unseeded references of the training env, never on the paper tasks or the "
        "leaderboard's held-out references. The value is that mean return over rl-zoo's evaluation episodes "
        "(higher is better; the reward is -tracking_weight (10) times the tracking error in m, per 5 ms step, so "
        "a return of -R over n steps is a mean error of R / (10 n) m; each study gives its references' length).",
    ]
    records = [json.loads(p.read_text()) for p in sorted(store.glob("*.json"))]
    if not records:
        lines += ["", "No study stored yet."]
    for rec in records:
        best = best_trial(rec)
        done = sum(t["state"] == "COMPLETE" for t in rec["trials"])
        pruned = sum(t["state"] == "PRUNED" for t in rec["trials"])
        lines += [
            "",
            f"## {rec['algo']} on {rec['env_id']}",
            "",
            f"- Command: `{rec['command']}`",
            f"- {len(rec['trials'])} trials ({done} complete, {pruned} pruned) of {rec['timesteps']:,} env steps each; "
            f"rl_zoo3 {rec['rl_zoo3']}, optuna {rec['optuna']}; git {rec['git_revision']}.",
            _env_line(rec.get("env_kwargs")),
            f"- Written into the recipe: {'yes' if rec.get('written') else 'no'}.",
            "",
            "| trial | state | value | train time (s) | hyperparameters |",
            "|---|---|---|---|---|",
        ]
        ranked = sorted(rec["trials"], key=lambda t: (t["value"] is None, -(t["value"] or 0.0)))
        for t in ranked:
            value = "-" if t["value"] is None else f"{t['value']:.1f}"
            state = "interrupted (RUNNING in the journal)" if t["state"] == "RUNNING" else t["state"]
            dur = "-" if t["duration_s"] is None else f"{t['duration_s']:.0f}"
            hp = ", ".join(f"{k}={v}" for k, v in t["hyperparams"].items())
            lines.append(f"| {t['number']} | {state} | {value} | {dur} | {hp} |")
        if best is not None:
            lines += ["", f"Best: trial {best['number']}, value {best['value']:.1f}."]
        lines += [
            "",
            "rl-zoo scores only the hyperparameters its samplers draw, so the recipe's own setting is not among "
            "the trials: whether the best trial beats it is not measured here. Train times are wall times on a "
            "shared machine.",
        ]
    return "\n".join(lines) + "\n"


def record_path(docs: Path) -> Path:
    """The record a sweep page is rendered from: ``sweep.json`` in the page's folder."""
    return docs.with_suffix("") / "sweep.json"


def load_record(docs: Path) -> dict[str, Any]:
    """The stored record of the page ``docs`` (FileNotFoundError naming it when absent)."""
    path = record_path(docs)
    if not path.is_file():
        raise FileNotFoundError(f"no record {path} to render {docs} from")
    return json.loads(path.read_text())


def _env_line(env_kwargs: dict[str, Any] | None) -> str:
    """The study's env arguments and what a return means on its references (older studies did not store them)."""
    if env_kwargs is None:
        return "- Env arguments: not stored with this study (the recipe's at its git revision)."
    args = ", ".join(f"{k}={v!r}" for k, v in env_kwargs.items())
    if "duration" not in env_kwargs:
        return f"- Env arguments: {args}."
    from cdra_gym.physics import ArmParams

    steps = round(float(env_kwargs["duration"]) / ArmParams().control_dt)
    return f"- Env arguments: {args}: {steps:,} steps per reference, a return of -1000 is a mean error of {1000 / (10 * steps):.3g} m."


def render(record: dict[str, Any], docs: Path) -> str:
    """The markdown page of a record (pure: nothing but the record and the page's name)."""
    fig_dir = docs.with_suffix("")
    lines = [
        "# RL tuning: variants measured side by side",
        "",
        f"Measured by `{record['command']}`; this page is rendered from its record",
        f"[{fig_dir.name}/sweep.json]({fig_dir.name}/sweep.json) by `python -m agents.rl.sweep --render-only --docs "
        f"docs/{docs.name}`. Every variant overrides the sweep's base hyperparameter file",
        "(`defaults.base` in the sweep file: agents/rl/sweep_base.yaml, hyperparams.yaml as it was when the",
        "sweep ran), trains one seed on its env and is then evaluated",
        "deterministically on the two paper tasks (env seed 0), on the physics plant. MSE in m^2 as in",
        "the paper's Eq. 3 (both coordinates); 'chatter' is the mean absolute change of the action from",
        "one 5 ms step to the next (action units: 1 is pi rad of pulley command in position mode, the",
        f"full rate limit in rate mode, the acceleration limit in acceleration mode). Target for the best RL baseline: MSE <= {RL_MSE_TARGET:g} on both tasks.",
        f"Train times are wall times on {record['machine']}.",
        "",
        "| variant | algo | steps | seed | what changes from the base file | rhombus MSE | circle MSE | "
        "rhombus chatter | train time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(record["results"], key=lambda r: max(t["mse"] for t in r["tasks"].values())):
        t = r["tasks"]
        lines.append(
            f"| {r['name']} | {r['algo']} | {r['timesteps']:,} | {r['seed']} | {r['description']} | "
            f"{t['rhombus']['mse']:.2e} | "
            f"{t['circle']['mse']:.2e} | {t['rhombus']['action_change']:.3f} | {r['train_wall_time_s'] / 60:.1f} min |"
        )
    if record.get("notes"):
        lines += [
            "",
            "## What the table shows",
            "",
            "(The record's `notes`, written from these runs when they were measured.)",
            "",
            record["notes"].strip(),
        ]
    lines += ["", "![learning curves](" + fig_dir.name + "/learning_curves.png)", ""]
    return "\n".join(lines)


def render_tuning_page(docs: Path) -> str:
    """docs/rl_tuning.md (the first sweep) rendered from its record (for benchmarks.pages)."""
    return render(load_record(docs / "rl_tuning.md"), docs / "rl_tuning.md")


def render_tuning_accel_page(docs: Path) -> str:
    """docs/rl_tuning_accel.md (the acceleration-mode sweep) rendered from its record."""
    return render(load_record(docs / "rl_tuning_accel.md"), docs / "rl_tuning_accel.md")
