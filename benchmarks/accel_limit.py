"""What the acceleration mode's limit leaves a controller to track: ik-bc acting in the ``acceleration``
mode at several ``accel_limit`` values on every leaderboard task, beside ik-bc in ``rate`` mode and
``hold``. Writes docs/accel_limit.json and docs/accel_limit.md (rendered from the JSON alone).

The RL track acts in the acceleration mode (an action a changes each pulley's speed by
a * accel_limit * dt, the speed staying within the rate limit) with the env's default limit,
``DEFAULT_ACCEL_LIMIT``. ``ik-bc`` in that mode (``ik-bc-accel``, residual-sac's base) is the
model-based law as it can act there, so its score at a limit bounds from above what that limit
costs: a learner in the same MDP meets the same limit.

    python -m benchmarks.accel_limit [--limits 20 80 320 1280 5000] [--tasks TASK ...]
        [--suite quick] [--max-steps N] [--out docs/accel_limit.md] [--render-only]

Each result is stored in the JSON as it finishes; a run started again with the same protocol keeps
the stored results and measures the rest (``--fresh``: measure everything again).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import agents
import cdra_gym
from agents.argtypes import int_at_least, positive_float
from benchmarks.pages import replace_text
from benchmarks.reports.accel_limit import render
from cdra_gym.envs.cdra_env import DEFAULT_ACCEL_LIMIT
from cdra_gym.evaluation import SUITES, TASK_WORLDS, run_task
from cdra_gym.physics import ArmParams
from cdra_gym.provenance import git_revision

REPO = Path(__file__).resolve().parents[1]
LIMITS = (DEFAULT_ACCEL_LIMIT, 80.0, 320.0, 1280.0, 5000.0)
"""accel_limit values measured by default, rad/s^2 (the env's default first)."""
REFERENCES = ("ik-bc", "hold")
"""Agents scored once per task in rate mode, beside ik-bc-accel's limits."""
KEEP = ("mse", "rmse_mm", "max_error_mm", "time_on_stop_s", "time_slack_s", "time_at_slip_s")


def _row_key(row: dict[str, Any]) -> tuple[str, str, float | None]:
    return row["agent"], row["task"], row["accel_limit"]


def measure_row(agent: str, task: str, accel_limit: float | None, suite: str, max_steps: int | None) -> dict[str, Any]:
    """One agent on one task: ``ik-bc-accel`` at ``accel_limit`` (acceleration mode), or a reference
    agent in rate mode (``accel_limit`` None)."""
    env_kwargs = None if accel_limit is None else {"action_mode": "acceleration", "accel_limit": accel_limit}
    metrics, _ = run_task(agents.make(agent), task, suite=suite, max_steps=max_steps, env_kwargs=env_kwargs)
    return {"agent": agent, "task": task, "accel_limit": accel_limit, **{k: metrics[k] for k in KEEP}}


def plan(limits: list[float], tasks: list[str]) -> list[tuple[str, str, float | None]]:
    """(agent, task, accel_limit) of every result, task by task."""
    cells: list[tuple[str, str, float | None]] = []
    for task in tasks:
        cells += [(a, task, None) for a in REFERENCES]
        cells += [("ik-bc-accel", task, float(lim)) for lim in limits]
    return cells


def measure(path: Path, protocol: dict[str, Any], fresh: bool = False) -> dict[str, Any]:
    """Every result of ``protocol`` into ``path`` (the JSON), stored one by one as it finishes; the
    stored results of the same protocol are kept unless ``fresh``."""
    rows: list[dict[str, Any]] = []
    if path.is_file() and not fresh:
        old = json.loads(path.read_text())
        if old.get("protocol") == protocol:
            rows = old["rows"]
    done = {_row_key(r) for r in rows}
    cells = plan(protocol["limits"], protocol["tasks"])
    data = {"git_revision": git_revision(REPO), "cdra_gym": cdra_gym.__version__, "protocol": protocol, "rows": rows}
    todo = [c for c in cells if c not in done]
    for i, (agent, task, limit) in enumerate(todo, 1):
        row = measure_row(agent, task, limit, protocol["suite"], protocol["max_steps"])
        rows.append(row)
        replace_text(path, json.dumps(data, indent=1) + "\n")
        where = "rate mode" if limit is None else f"accel_limit {limit:g}"
        print(f"[{i}/{len(todo)}] {agent} on {task}, {where}: MSE {row['mse']:.3g} m^2", file=sys.stderr, flush=True)
    order = {c: i for i, c in enumerate(cells)}
    data["rows"] = sorted((r for r in rows if _row_key(r) in order), key=lambda r: order[_row_key(r)])
    replace_text(path, json.dumps(data, indent=1) + "\n")
    return data


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.accel_limit",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--limits",
        type=positive_float,
        nargs="+",
        default=list(LIMITS),
        help=f"accel_limit values to score ik-bc-accel at, rad/s^2 (default {' '.join(f'{v:g}' for v in LIMITS)})",
    )
    parser.add_argument(
        "--tasks",
        nargs="+",
        choices=list(TASK_WORLDS),
        default=list(TASK_WORLDS),
        metavar="TASK",
        help=f"leaderboard tasks (default: all of {', '.join(TASK_WORLDS)})",
    )
    parser.add_argument(
        "--suite", choices=sorted(SUITES), default="quick", help="held-out references of this budget (default quick)"
    )
    parser.add_argument(
        "--max-steps", type=int_at_least(1), default=None, help="cap each episode at N steps, >= 1 (a smoke run)"
    )
    parser.add_argument(
        "--out", type=Path, default=REPO / "docs" / "accel_limit.md", help="page to write, its JSON beside it"
    )
    parser.add_argument("--render-only", action="store_true", help="rebuild the page from its JSON without measuring")
    parser.add_argument("--fresh", action="store_true", help="measure every result again, keeping none stored")
    args = parser.parse_args(argv)
    if args.out.suffix != ".md":
        parser.error(f"--out names the page, a .md file, got {args.out}")
    path = args.out.with_suffix(".json")
    if args.render_only:
        if not path.is_file():
            parser.error(f"--render-only: no {path} to render from")
        data = json.loads(path.read_text())
    else:
        protocol = {
            "limits": sorted(set(args.limits)),
            "tasks": list(dict.fromkeys(args.tasks)),
            "suite": args.suite,
            "heldout_seeds": list(SUITES[args.suite].heldout_seeds),
            "heldout_duration": SUITES[args.suite].heldout_duration,
            "max_steps": args.max_steps,
            "track_limit": DEFAULT_ACCEL_LIMIT,
            "backlash": ArmParams().backlash,
            "pulley_max_speed": ArmParams().pulley_max_speed,
        }
        data = measure(path, protocol, fresh=args.fresh)
    replace_text(args.out, render(data))
    print(args.out)


if __name__ == "__main__":
    main()
