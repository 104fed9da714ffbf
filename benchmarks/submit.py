"""Put an outside agent's row on the published leaderboard: a submission JSON, and its merge.

    python -m benchmarks.submit row --run runs/mine --agent my_pkg.agent:make --out my_row.json
    python -m benchmarks.submit merge my_row.json --docs docs

``row`` takes one agent's rows out of a finished leaderboard run (``--out`` of
``benchmarks.leaderboard``), with the run's budget, held-out suite, git revision and command and the
agent's first-seed episodes on the paper tasks: one JSON file, the submission. ``merge`` (what a
maintainer runs) checks it against the published board (same budget and held-out suite, valid
figures, an agent not on the board unless ``--replace``), adds its rows, recomputes the cells, draws
its episode figures and re-renders docs/leaderboard.md, docs/leaderboard.html and
docs/reproduction.md. See docs/submit.md.
"""

from __future__ import annotations

import argparse
import json
import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.jobs import file_safe, job_id, write_json_atomic

REPO = Path(__file__).resolve().parents[1]
FORMAT = "cdra-gym-leaderboard-submission/1"
"""The ``format`` of a submission JSON."""
SUITE_KEYS = ("budget", "heldout_seeds", "heldout_duration", "max_steps")
"""The run settings a submission must share with the board it joins."""
_EPISODE_KEYS = ("time", "ee_pos", "ref_pos", "pulley_angles")


def make_submission(run: Path, agent: str, name: str | None = None) -> dict[str, Any]:
    """The submission of ``agent``'s rows in the finished leaderboard run at ``run``; ``name``: the
    label its rows get on the board (default the agent spec). ValueError when the run has none."""
    from cdra_gym.paper import TASKS as PAPER_TASKS

    try:
        data = json.loads((Path(run) / "leaderboard.json").read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{run}/leaderboard.json: not a finished leaderboard run ({exc})") from exc
    rows = [r for r in data.get("rows", []) if r.get("agent") == agent]
    if not rows:
        on_board = sorted({r.get("agent") for r in data.get("rows", [])})
        raise ValueError(f"{run} has no row of agent {agent!r}; its agents: {', '.join(map(str, on_board))}")
    failed = [f for f in data.get("skipped", []) if f.get("agent") == agent]
    if failed:
        raise ValueError(f"{len(failed)} job(s) of {agent!r} did not finish ok in {run}: {failed[0]['id']}; rerun them")
    label = name or agent
    episodes = {}
    first = min(r["seed"] for r in rows)
    for r in rows:
        if r["seed"] == first and r["task"] in PAPER_TASKS:
            npz = Path(run) / "episodes" / f"{job_id({'kind': 'eval', **r})}.npz"
            if npz.is_file():
                ep = np.load(npz)
                episodes[r["task"]] = {k: ep[k].tolist() for k in _EPISODE_KEYS}
    meta = data["meta"]
    return {
        "format": FORMAT,
        "agent": label,
        "spec": agent,
        "rows": [{**r, "agent": label} for r in rows],
        "episodes": episodes,
        "run": {k: meta.get(k) for k in (*SUITE_KEYS, "git_revision", "command", "date", "wall_time_s")},
    }


def check_submission(sub: Any, board: dict[str, Any], replace: bool = False) -> list[str]:
    """What is wrong with submission ``sub`` for the published ``board`` (empty when it can be merged)."""
    from benchmarks.leaderboard_record import ROW_KEYS
    from cdra_gym.evaluation import TASK_WORLDS

    if not isinstance(sub, dict) or sub.get("format") != FORMAT:
        return [f"not a submission (format must be {FORMAT!r})"]
    faults = []
    agent = sub.get("agent")
    if not isinstance(agent, str) or not agent:
        faults.append("no agent name")
    run, meta = sub.get("run") or {}, board["meta"]
    for key in SUITE_KEYS:
        if run.get(key) != meta.get(key):
            faults.append(f"{key} {run.get(key)!r} differs from the board's {meta.get(key)!r}")
    rows = sub.get("rows")
    if not isinstance(rows, list) or not rows:
        return [*faults, "no rows"]
    for i, r in enumerate(rows):
        if not isinstance(r, dict) or r.get("agent") != agent:
            faults.append(f"row {i}: not a row of {agent!r}")
            continue
        if r.get("task") not in TASK_WORLDS or r.get("task") not in meta.get("tasks", []):
            faults.append(f"row {i}: task {r.get('task')!r} is not one of the board's")
        missing = [k for k in ROW_KEYS if k not in r]
        if missing:
            faults.append(f"row {i}: missing {', '.join(missing)}")
        mse = r.get("mse")
        if not isinstance(mse, int | float) or isinstance(mse, bool) or not math.isfinite(mse) or mse < 0:
            faults.append(f"row {i}: mse must be a finite number >= 0, got {mse!r}")
        if not isinstance(r.get("seed"), int) or isinstance(r.get("seed"), bool):
            faults.append(f"row {i}: seed must be an int, got {r.get('seed')!r}")
    keys = [(r.get("task"), r.get("seed")) for r in rows if isinstance(r, dict)]
    if len(set(keys)) != len(keys):
        faults.append("two rows share a task and seed")
    if not replace and any(r.get("agent") == agent for r in board["rows"]):
        faults.append(f"agent {agent!r} is on the board already (--replace to replace its rows)")
    return faults


def merge_submission(sub: dict[str, Any], docs: Path, replace: bool = False) -> dict[str, Any]:
    """Add a checked submission to the board published in ``docs`` and re-render its pages; returns
    the new leaderboard.json data. ValueError listing the faults (nothing written then).

    As ``benchmarks.leaderboard_publish.publish`` does (``install_board``), every file is written
    beside its place first and then moved there, a replaced agent's old figures removed last: a merge
    killed while writing leaves the published pages and data as they were."""
    import tempfile

    from agents.figures import episode_figure
    from benchmarks.leaderboard_publish import install_board
    from benchmarks.leaderboard_record import aggregate_cells, read_board
    from benchmarks.reports.leaderboard import our_figures

    docs = Path(docs)
    target = docs / "leaderboard"
    board, fault = read_board(target / "leaderboard.json")
    if fault:
        raise ValueError(f"nothing merged: {fault}")
    faults = check_submission(sub, board, replace)
    if faults:
        raise ValueError("the submission cannot be merged: " + "; ".join(faults))
    agent = sub["agent"]
    figs = board["figures"]
    old_files = [e["file"] for e in figs["episodes"] if e["agent"] == agent]
    figs["episodes"] = [e for e in figs["episodes"] if e["agent"] != agent]
    by_task = {r["task"]: r for r in sorted(sub["rows"], key=lambda r: -r["seed"])}  # the first seed's row
    board["rows"] = [r for r in board["rows"] if r["agent"] != agent] + sub["rows"]
    board["cells"] = aggregate_cells(board["rows"])
    merged = [m for m in board["meta"].get("merged", []) if m.get("agent") != agent]
    date = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    merged.append({"agent": agent, "spec": sub.get("spec"), "date": date, **sub["run"]})
    board["meta"]["merged"] = merged
    if agent not in board["meta"]["agents"]:
        board["meta"]["agents"] = [*board["meta"]["agents"], agent]
    earlier = our_figures(target)
    with tempfile.TemporaryDirectory() as drawn_dir:
        drawn: dict[str, Path] = {}
        for task, ep in sorted(sub.get("episodes", {}).items()):
            if task not in by_task:
                continue
            row = by_task[task]
            name = f"{file_safe(agent)}_{task}.png"
            title = f"{agent} on {task} (seed {row['seed']}): MSE {row['mse']:.3g} m^2"
            arrays = {k: np.asarray(ep[k], dtype=float) for k in _EPISODE_KEYS}
            drawn[name] = episode_figure(arrays, title, Path(drawn_dir) / name)
            figs["episodes"].append({"agent": agent, "task": task, "file": name})
        install_board(docs, board, drawn, sorted((set(earlier) - set(old_files)) | set(drawn)))
    return board


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.submit",
        description="Make a leaderboard submission from a finished run (row), or merge one into the published "
        "board (merge). Exit status 0 on success, 2 for bad arguments or a submission that cannot be merged.",
    )
    sub = ap.add_subparsers(dest="command", required=True)
    row = sub.add_parser("row", help="write one agent's rows of a finished leaderboard run as a submission JSON")
    row.add_argument("--run", type=Path, required=True, help="the leaderboard run dir (its --out)")
    row.add_argument("--agent", required=True, help="the agent spec as the run names it (e.g. my_pkg.agent:make)")
    row.add_argument("--name", help="the label of its rows on the board (default: the agent spec)")
    row.add_argument("--out", type=Path, required=True, help="the submission JSON to write")
    merge = sub.add_parser("merge", help="add a submission to the board published in --docs and re-render it")
    merge.add_argument("submission", type=Path, help="the submission JSON")
    merge.add_argument("--docs", type=Path, default=REPO / "docs", help="the docs dir of the board (default docs/)")
    merge.add_argument("--replace", action="store_true", help="replace the rows of an agent already on the board")
    args = ap.parse_args(argv)
    try:
        if args.command == "row":
            data = make_submission(args.run, args.agent, args.name)
            write_json_atomic(args.out, data)
            print(f"{len(data['rows'])} rows of {data['agent']!r} ({data['run']['budget']} budget) -> {args.out}")
        else:
            try:
                data = json.loads(args.submission.read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"{args.submission}: {exc}") from exc
            if not (args.docs / "leaderboard" / "leaderboard.json").is_file():
                raise ValueError(f"{args.docs} holds no published board (leaderboard/leaderboard.json)")
            merge_submission(data, args.docs, args.replace)
            print(f"merged {data['agent']!r} into {args.docs / 'leaderboard.md'} and {args.docs / 'leaderboard.html'}")
    except ValueError as exc:
        ap.error(str(exc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
