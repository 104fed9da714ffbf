"""The benchmark leaderboard: every agent on the same tasks under the same protocol.

    python -m benchmarks.leaderboard --budget smoke --out runs/smoke

Runs every (agent, training seed, task) job, writes each finished job as ``DIR/jobs/<id>.json``
at once (atomically, with the job's whole spec and the git revision that ran it), then
``DIR/leaderboard.json`` (``{"rows": [...], "failed": [...]}``), ``DIR/leaderboard.html`` (sortable
tables, ``benchmarks.reports.leaderboard_html``), ``DIR/leaderboard.md`` (mean +- std
over seeds, IQM with a 95% bootstrap interval, seeds per cell) and figures in ``DIR/figures/``.

One run at a time per DIR (``DIR/.leaderboard.lock``, released by the OS if the run is killed; the
pool workers end with it). ``--resume`` reuses only the finished jobs whose stored spec matches the
planned one and whose stored result is valid (``benchmarks.jobs.result_fault``), and reruns the
others, each named with the reason; without it, the run replaces the results, model dirs and
figures that the leaderboard wrote in DIR and keeps every other file. ``--publish`` copies the run
into docs/ only when every job finished ok and its scope (budget, seeds, agents, tasks) is the
published board's, unless ``--publish-anyway``. Exit status 1 when any job did not finish ok or
the publish was refused after the run. See ``--help`` and docs/leaderboard.md.

This module is the command line. The leaderboard itself: the budgets, agents, tasks and typed
job dicts in ``benchmarks.leaderboard_plan``; the output dir, the execution and the report in
``benchmarks.leaderboard_runner``; leaderboard.md and the figures in ``benchmarks.reports.leaderboard``
(the web page in ``benchmarks.reports.leaderboard_html``); the record's validation in
``benchmarks.leaderboard_record``; ``--publish`` in ``benchmarks.leaderboard_publish``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from benchmarks.leaderboard_plan import BUDGETS, TASKS
from benchmarks.leaderboard_publish import PublishRefused
from benchmarks.leaderboard_runner import OutputLocked, run

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------- CLI
def main(argv: list[str] | None = None) -> int:
    visible = [b for b in BUDGETS if b != "tiny"]
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.leaderboard",
        description="Run every agent on the same tasks under one protocol and write leaderboard.json, "
        "leaderboard.md and figures into --out. Exit status: 0 when every job finished ok, 1 when any did not "
        "(listed on stderr) or --publish was refused after the run, 2 for bad arguments, an unusable --out, one "
        "in use by another run or a --publish refused before it.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="budgets:\n"
        + "\n".join(
            f"  {b}: {BUDGETS[b].seeds} seed(s), RL steps {BUDGETS[b].train_steps}, {BUDGETS[b].cost}" for b in visible
        ),
    )
    ap.add_argument(
        "--budget",
        required=True,
        choices=list(BUDGETS),
        metavar="{" + ",".join(visible) + "}",
        help="compute budget (see below)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output directory (jobs/, models/, episodes/, leaderboard.json, leaderboard.md, figures/); created if "
        "absent, must be writable. A run holds its lock (.leaderboard.lock): a second run into it stops at once. "
        "Without --resume, the earlier results in it are replaced; files the leaderboard did not write are kept",
    )
    ap.add_argument(
        "--agents",
        nargs="+",
        help="agents to run (default: the budget's list). NAME or, for ppo/sac/td3 and residual-sac, NAME:VARIANT "
        "with VARIANT budget (train at the budget on CDRA-Track-v0, the default), shipped (agents/rl/checkpoints; "
        "not residual-sac), task "
        "(train on the evaluated paper task), rand (train at the budget on CDRA-Track-Randomized-v0) or world (train "
        "at the budget on the evaluated world's own Track env: CDRA-Track-Horizontal-v0 for the horizontal tasks...). "
        "An agent from outside the project: MODULE:FACTORY (MODULE importable, e.g. on PYTHONPATH; FACTORY() "
        "returns a callable obs -> action, an SB3 model or an object with reset(env) and act(obs, info); an "
        "action_mode attribute picks the env's mode, default rate), an rl-zoo run directory (LOG/ALGO/ENV_N, "
        "scored in its recipe's action mode inside its wrappers), or the path of a stable-baselines3 model "
        ".zip (scored in rate mode); see docs/submit.md",
    )
    ap.add_argument(
        "--tasks",
        nargs="+",
        choices=TASKS,
        metavar="TASK",
        help=f"tasks to run (default: all): rhombus, circle, heldout, each also as TASK-WORLD in a harder world "
        f"(-horizontal, -softcable, -randomized; see docs/presets.md): {', '.join(TASKS)}",
    )
    ap.add_argument("--seeds", type=int, help="training seeds per RL agent (default: the budget's)")
    ap.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="parallel jobs: local processes (1: in this process), or the CPUs of a local Ray (default: min(2, CPUs)); "
        "at least 1, and capped, with a note, at the CPUs this process may use and at the jobs there are to run",
    )
    ap.add_argument(
        "--resume",
        action="store_true",
        help="keep the finished jobs in --out whose whole spec matches this run's (budget-derived settings: "
        "training steps and overrides, held-out seeds and duration, max steps; agent, task, seed, env id, "
        "training config) and run the rest; says how many were reused and lists those rerun because their spec "
        "changed or their stored result is not valid (a line naming the file and the fault). The code revision need not match: each result records its git revision, and reused ones "
        "from another revision are reported",
    )
    ap.add_argument(
        "--backend", choices=("local", "ray"), default="local", help="local process pool or Ray tasks (default local)"
    )
    ap.add_argument("--ray-address", help="address of an existing Ray cluster (default: start a local Ray)")
    ap.add_argument(
        "--publish",
        action="store_true",
        help="also write docs/leaderboard.md and docs/leaderboard.html, their figures in docs/leaderboard/ (replacing "
        "only the figures an earlier --publish put there) and docs/reproduction.md, and say what they replaced; only when every job "
        "finished ok and the run's budget, seeds, agents and tasks are the published board's (checked before "
        "any job runs, and again before docs/ is touched): otherwise nothing is published and the exit status "
        "is 2 before the run, 1 after it",
    )
    ap.add_argument(
        "--docs",
        type=Path,
        default=REPO / "docs",
        help="where --publish writes the pages and their data (default: docs/ of the checkout)",
    )
    ap.add_argument(
        "--publish-anyway",
        action="store_true",
        help="with --publish: publish even a run with failed jobs or of another budget, seeds, agents or tasks "
        "than the published board's (the reasons are printed beside what it replaced)",
    )
    args = ap.parse_args(argv)
    if args.ray_address and args.backend != "ray":
        ap.error("--ray-address needs --backend ray")
    if args.publish_anyway and not args.publish:
        ap.error("--publish-anyway needs --publish")
    if args.docs.exists() and not args.docs.is_dir():
        ap.error(f"--docs {args.docs} is a file, not a directory")
    command = "python -m benchmarks.leaderboard " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        data = run(
            BUDGETS[args.budget],
            args.out,
            agents=args.agents,
            tasks=args.tasks,
            seeds=args.seeds,
            workers=args.workers,
            resume=args.resume,
            backend=args.backend,
            ray_address=args.ray_address,
            command=command,
            publish_to=args.docs if args.publish else None,
            publish_anyway=args.publish_anyway,
        )
        refused = None
    except PublishRefused as exc:
        if exc.data is None:  # refused before the run
            ap.error(str(exc))
        data, refused = exc.data, str(exc)
    except (ValueError, OutputLocked) as exc:
        ap.error(str(exc))
    n_ok, n_skip = len(data["rows"]), len(data["skipped"])
    print(f"{n_ok} jobs ok, {n_skip} not run; {data['meta']['wall_time_s']:.0f} s. See {args.out / 'leaderboard.md'}")
    if data["failed"]:
        print(f"{len(data['failed'])} job(s) did not finish ok:", file=sys.stderr)
        for f in data["failed"]:
            first = f["reason"].splitlines()[0][:200] if f["reason"] else ""
            print(f"  {f['id']}: {f['status']}: {first}", file=sys.stderr)
    if refused:
        print(refused, file=sys.stderr)
    return 1 if data["failed"] or refused else 0


if __name__ == "__main__":
    raise SystemExit(main())
