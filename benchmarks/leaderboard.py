"""The benchmark leaderboard: every agent on the same tasks under the same protocol.

    python -m benchmarks.leaderboard --budget smoke --out runs/smoke

Runs every (agent, training seed, task) job, writes each finished job as ``DIR/jobs/<id>.json``
at once (atomically, with the job's whole spec and the git revision that ran it), then
``DIR/leaderboard.json`` (``{"rows": [...], "failed": [...]}``), ``DIR/leaderboard.html`` (sortable
tables, ``benchmarks.leaderboard_html``), ``DIR/leaderboard.md`` (mean +- std
over seeds, IQM with a 95% bootstrap interval, seeds per cell) and figures in ``DIR/figures/``.

One run at a time per DIR (``DIR/.leaderboard.lock``, released by the OS if the run is killed; the
pool workers end with it). ``--resume`` reuses only the finished jobs whose stored spec matches the
planned one and whose stored result is valid (``benchmarks.jobs.result_fault``), and reruns the
others, each named with the reason; without it, the run replaces the results, model dirs and
figures that the leaderboard wrote in DIR and keeps every other file. ``--publish`` copies the run
into docs/ only when every job finished ok and its scope (budget, seeds, agents, tasks) is the
published board's, unless ``--publish-anyway``. Exit status 1 when any job did not finish ok or
the publish was refused after the run. See ``--help`` and docs/leaderboard.md.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import os
import re
import shutil
import sys
import time
from collections import Counter, defaultdict
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.common import RL_MSE_TARGET
from benchmarks.aggregate import FLOOR_AGENT, N_BOOT, REFERENCE_AGENTS, normalised_scores
from benchmarks.jobs import (
    MODEL_SPEC,
    RL_ALGOS,
    SAFETY_KEYS,
    VARIANTS,
    die_with_parent,
    file_safe,
    is_model_dir,
    job_id,
    read_episode,
    result_fault,
    run_job,
    spec_diff,
    write_json_atomic,
)
from benchmarks.leaderboard_html import render_html
from benchmarks.leaderboard_plan import BUDGETS, TASKS, Budget, budget_scope, plan, rl_track
from benchmarks.leaderboard_record import ROW_KEYS, aggregate_cells, read_board
from cdra_gym.evaluation import EVAL_SEED, TASK_WORLDS
from cdra_gym.paper import TASKS as PAPER_TASKS
from cdra_gym.paper import TRACKING_MSE as PAPER_MSE
from cdra_gym.provenance import git_revision

REPO = Path(__file__).resolve().parents[1]
MSE_TARGET = RL_MSE_TARGET
LOCK_NAME = ".leaderboard.lock"
"""The lock file in --out that one run at a time holds (fcntl.flock; the holder's pid inside)."""
FIGURE_MANIFEST = ".leaderboard-figures.json"
"""The list of figures the leaderboard wrote into a figures dir (the only ones it deletes there)."""
_RESULT_NAME = re.compile(r"^(train|eval)__[A-Za-z0-9._-]+\.json$")


# ---------------------------------------------------------------------------- the output dir
class OutputLocked(RuntimeError):
    """Another leaderboard run holds the lock of the output dir."""


def check_out(out: Path) -> None:
    """Create ``out`` if needed and check that it is a writable directory (a probe file is made and
    removed: permission bits are not the whole story); ValueError saying what is wrong."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot create the directory ({exc.strerror or exc})") from exc
    probe = out / f".leaderboard-probe-{os.getpid()}"
    try:
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out {out} is not writable ({exc.strerror or exc})") from exc


@contextmanager
def lock_out(out: Path):
    """Hold ``out/.leaderboard.lock`` (fcntl.flock, with this pid written in it) for the block;
    OutputLocked naming the holder's pid at once if another run holds it. The OS releases the lock
    of a killed run."""
    path = out / LOCK_NAME
    f = open(path, "a+")  # noqa: SIM115 (held for the block)
    try:
        try:
            import fcntl
        except ImportError:  # no flock (Windows): runs are not serialised
            yield
            return
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            pid = f.read().strip() or "unknown"
            raise OutputLocked(
                f"{out} is in use by another leaderboard run (pid {pid}, lock {path}): "
                "wait for it to end or choose another --out"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        yield
    finally:
        f.close()


def _is_result_file(path: Path) -> bool:
    """Whether ``path`` is a job result the leaderboard wrote (its name and content)."""
    if not _RESULT_NAME.match(path.name):
        return False
    try:
        res = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(res, dict) and res.get("id") == path.stem and isinstance(res.get("job"), dict)


def clear_previous(out: Path, train_jobs: list[dict]) -> None:
    """Before a fresh run: delete the job results of earlier runs and the model dirs this run
    trains, only what the leaderboard wrote (foreign files stay); ValueError, before deleting
    anything, if a model dir to train is not the leaderboard's."""
    dirs = [Path(j["dir"]) for j in train_jobs if Path(j["dir"]).exists()]
    foreign = [d for d in dirs if not (d.is_dir() and is_model_dir(d))]
    if foreign:
        raise ValueError(
            f"{foreign[0]} is in the way of a model dir and was not written by the leaderboard; move it away"
        )
    for d in dirs:  # a fresh run retrains: stale models must not be picked up
        shutil.rmtree(d)
    for p in sorted((out / "jobs").glob("*.json")):
        if _is_result_file(p):
            p.unlink()


def reusable(
    train_jobs: list[dict], eval_jobs: list[dict], done: dict[str, dict], faults: dict[str, str] | None = None
) -> tuple[dict, dict]:
    """(results to reuse by id, reason by id of the finished jobs to rerun) for --resume: a finished
    job is reused only if its stored spec is the planned one (every key but where it reported
    progress), a training only with its model in place, an evaluation only with its training reused;
    a stored result in ``faults`` (``load_done``'s, by id) is rerun with its fault as the reason."""
    reused: dict[str, dict] = {}
    rerun: dict[str, str] = {}
    faults = faults or {}
    for job in train_jobs:
        jid = job_id(job)
        if jid in faults:
            rerun[jid] = faults[jid]
            continue
        if jid not in done:
            continue
        diff = spec_diff(done[jid].get("job"), job)
        marker = Path(job["dir"]) / MODEL_SPEC
        if diff:
            rerun[jid] = f"spec changed ({', '.join(diff)})"
        elif not (Path(job["dir"]) / "model.zip").exists() or not marker.exists():
            rerun[jid] = f"no model in {job['dir']}"
        else:
            reused[jid] = {**done[jid], "dir": job["dir"]}
    for job in eval_jobs:
        jid = job_id(job)
        if jid in faults:
            rerun[jid] = faults[jid]
            continue
        if jid not in done:
            continue
        diff = spec_diff(done[jid].get("job"), job)
        if diff:
            rerun[jid] = f"spec changed ({', '.join(diff)})"
        elif job.get("needs") and job["needs"] not in reused:
            rerun[jid] = f"its training {job['needs']} runs again"
        else:
            reused[jid] = done[jid]
    return reused, rerun


def _say_reused(console, reused: dict[str, dict], rerun: dict[str, str], revision: str) -> None:
    revs = Counter(r.get("git_revision", "unknown") for r in reused.values())
    line = f"reused {len(reused)} finished jobs"
    if set(revs) - {revision}:
        line += " (from git " + ", ".join(f"{k}: {n}" for k, n in revs.most_common()) + f"; this is {revision})"
    console.print(line)
    for jid, why in sorted(rerun.items()):
        console.print(f"rerun {jid}: {why}", soft_wrap=True, markup=False)  # one line per job, whatever the width


# ---------------------------------------------------------------------------- execution
def _executor(backend: str, workers: int, ray_address: str | None):
    """A submit(fn, job) -> Future function and a shutdown function for the chosen engine."""
    if backend == "ray":
        import ray

        if not ray.is_initialized():
            ray.init(
                address=ray_address,
                num_cpus=None if ray_address else workers,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": {"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}},
            )
        remote = ray.remote(num_cpus=1)(run_job)
        return (lambda job: remote.remote(job).future()), (lambda: None)
    if workers <= 1:
        pool = cf.ThreadPoolExecutor(max_workers=1)  # in-process, the main thread keeps the display
    else:
        import multiprocessing as mp

        pool = cf.ProcessPoolExecutor(  # workers end with this process, even when it is killed
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        )
    return (lambda job: pool.submit(run_job, job)), (lambda: pool.shutdown(wait=True, cancel_futures=True))


def execute(jobs: list[dict], submit, out: Path, progress, label: str, revision: str = "unknown") -> dict[str, dict]:
    """Hand every job to the engine, show progress, write each result the moment it arrives."""
    results = {}
    overall = progress.add_task(f"[bold]{label}", total=len(jobs))
    running: dict[str, int] = {}
    futures = {}
    for job in jobs:
        job["progress"] = str(out / "progress" / f"{job_id(job)}.json")
        futures[submit(job)] = job
    pending = set(futures)
    while pending:
        done, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
        for fut in done:
            job = futures[fut]
            res = fut.result()
            _store(res, out, revision)
            results[res["id"]] = res
            progress.advance(overall)
            if res["id"] in running:
                progress.remove_task(running.pop(res["id"]))
            progress.console.print(_describe(res))
        for fut in pending:  # per-job progress, from the files the jobs write
            jid = job_id(futures[fut])
            pf = out / "progress" / f"{jid}.json"
            try:
                state = json.loads(pf.read_text())
            except (OSError, ValueError):
                continue
            if jid not in running:
                running[jid] = progress.add_task(jid, total=state["total"])
            progress.update(running[jid], completed=state["done"], total=state["total"])
    return results


def _store(res: dict, out: Path, revision: str) -> None:
    res.setdefault("git_revision", revision)  # of the code that ran the job (--resume reports it)
    episode = res.pop("episode", None)
    if episode is not None:
        ep_dir = out / "episodes"
        ep_dir.mkdir(parents=True, exist_ok=True)
        tmp = ep_dir / f".{res['id']}.tmp.npz"
        np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in episode.items()})
        os.replace(tmp, ep_dir / f"{res['id']}.npz")
    write_json_atomic(out / "jobs" / f"{res['id']}.json", res)


def _describe(res: dict) -> str:
    if res["status"] != "ok":
        return f"{res['id']}: {res['status']} ({res['reason'].splitlines()[0][:160]})"
    if res["job"]["kind"] == "train":
        return f"{res['id']}: {res['num_timesteps']} steps in {res['wall_time_s']:.0f} s"
    return f"{res['id']}: MSE {res['mse']:.3g} m^2, RMSE {res['rmse_mm']:.1f} mm ({res['job_wall_time_s']:.0f} s)"


def load_done(out: Path) -> tuple[dict[str, dict], dict[str, str]]:
    """(the valid results with status ok in DIR/jobs, by id: what --resume may skip; what is wrong,
    naming the file, with each stored result that is not valid, by id: what --resume reruns). A
    result is valid when ``benchmarks.jobs.result_fault`` finds nothing in it and, for an
    evaluation, its episode (DIR/episodes/<id>.npz) loads; a job that finished not ok (skipped,
    error) is in neither and simply runs again."""
    done: dict[str, dict] = {}
    faults: dict[str, str] = {}
    for p in sorted((out / "jobs").glob("*.json")):
        if not _RESULT_NAME.match(p.name):
            continue  # not named as the leaderboard names its results
        try:
            res = json.loads(p.read_text())
        except (OSError, ValueError) as exc:  # never half-written (atomic): damaged or edited by hand
            faults[p.stem] = f"{p}: unreadable ({type(exc).__name__}: {exc})"
            continue
        if isinstance(res, dict) and res.get("status") in ("skipped", "error") and res.get("id") == p.stem:
            continue
        fault = result_fault(res)
        if fault is None and res["id"] != p.stem:
            fault = f"holds the result of {res['id']}"
        if fault is None and res["job"]["kind"] == "eval":
            fault = read_episode(out / "episodes" / f"{p.stem}.npz")[1]
        if fault:
            faults[p.stem] = f"{p}: {fault}"
        else:
            done[p.stem] = res
    return done, faults


def run(
    budget: Budget,
    out: Path,
    agents: list[str] | None = None,
    tasks: list[str] | None = None,
    seeds: int | None = None,
    workers: int = 1,
    resume: bool = False,
    backend: str = "local",
    ray_address: str | None = None,
    command: str | None = None,
    quiet: bool = False,
    publish_to: Path | None = None,
    publish_anyway: bool = False,
) -> dict[str, Any]:
    """Run the leaderboard and write its outputs into ``out``; returns the leaderboard.json data
    (its "failed" entry lists the jobs that did not finish ok). ``publish_to``: also publish the
    run into that docs dir (see ``publish``), still holding the lock of ``out``; only a run whose
    every job finished ok and whose scope is the published board's, unless ``publish_anyway``.

    Raises ValueError for bad arguments or an unusable ``out`` (before any job runs or any file
    is deleted), among them PublishRefused when the planned run's scope is not the published
    board's; OutputLocked when another run holds ``out``'s lock; PublishRefused (its ``data`` the
    run's record) after the run when a job failed."""
    agents = list(agents or budget.agents)
    tasks = list(tasks or TASKS)
    bad = [t for t in tasks if t not in TASKS]
    if bad:
        raise ValueError(f"unknown tasks {bad}; valid: {', '.join(TASKS)}")
    seeds = budget.seeds if seeds is None else seeds
    if seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    train_jobs, eval_jobs = plan(budget, out, agents, tasks, seeds)
    if publish_to is not None and not publish_anyway:  # before any job runs: the scope is known
        scope = {"budget": budget.name, "seeds": seeds, "agents": agents, "tasks": tasks, **budget_scope(budget)}
        reasons = publish_refusals(scope, [], publish_to)
        if reasons:
            raise PublishRefused(
                f"--publish would replace the board published in {publish_to}: " + "; ".join(reasons) + ". "
                "Nothing ran; --publish-anyway publishes such a run, or leave out --publish"
            )
    check_out(out)
    with lock_out(out):
        data = _run(
            budget,
            out,
            train_jobs,
            eval_jobs,
            {"command": command, "seeds": seeds, "tasks": tasks, "agents": agents},
            workers=workers,
            resume=resume,
            backend=backend,
            ray_address=ray_address,
            quiet=quiet,
        )
        if publish_to is not None:
            from rich.console import Console

            for line in publish(out, publish_to, anyway=publish_anyway):
                Console(stderr=True, quiet=quiet).print(line, soft_wrap=True, markup=False)
    return data


def _run(
    budget: Budget,
    out: Path,
    train_jobs: list[dict],
    eval_jobs: list[dict],
    run_meta: dict[str, Any],
    workers: int,
    resume: bool,
    backend: str,
    ray_address: str | None,
    quiet: bool,
) -> dict[str, Any]:
    """``run`` once ``out`` is locked; ``run_meta`` (command, seeds, tasks, agents) goes into the meta."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True, quiet=quiet)
    revision = git_revision(REPO)
    if resume:
        reused, rerun = reusable(train_jobs, eval_jobs, *load_done(out))
        _say_reused(console, reused, rerun, revision)
    else:
        clear_previous(out, train_jobs)
        reused, rerun = {}, {}
    t0 = time.perf_counter()
    todo = [j for j in train_jobs if job_id(j) not in reused]
    if backend == "local" or not ray_address:  # processes on this machine: no more than it can run
        workers, note = cap_workers(workers, max(len(todo), sum(job_id(j) not in reused for j in eval_jobs)))
        if note:
            console.print(note, soft_wrap=True, markup=False)
    submit, shutdown = _executor(backend, workers, ray_address)
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
    try:
        with Progress(*columns, console=console, transient=False) as progress:
            results = {**reused, **execute(todo, submit, out, progress, "training", revision)}
            ready, blocked = [], []
            for job in eval_jobs:
                if job_id(job) in reused:
                    continue
                need = job.get("needs")
                if need and results.get(need, {}).get("status") != "ok":
                    reason = results.get(need, {}).get("reason", "training did not run")
                    blocked.append(
                        {"status": "skipped", "reason": f"training failed: {reason}", "job": job, "id": job_id(job)}
                    )
                else:
                    ready.append(job)
            for res in blocked:
                _store(res, out, revision)
                results[res["id"]] = res
            results.update(execute(ready, submit, out, progress, "evaluation", revision))
    finally:
        shutdown()
    wall = time.perf_counter() - t0
    evals = [results.get(job_id(j), {"status": "missing", "job": j, "id": job_id(j)}) for j in eval_jobs]
    trains = [results[job_id(j)] for j in train_jobs if job_id(j) in results]
    command = run_meta["command"]
    meta = {
        "budget": budget.name,
        **run_meta,
        "wall_time_s": wall,
        "resumed": resume,
        "reused": sorted(reused),
        "rerun": dict(sorted(rerun.items())),
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "git_revision": revision,
        "job_revisions": dict(
            Counter(r.get("git_revision", "unknown") for r in [*evals, *trains] if r["status"] != "missing")
        ),
        **budget_scope(budget),
        "rl_track": rl_track(train_jobs),
    }
    previous = out / "leaderboard.json"
    if resume and previous.exists():  # one record across sessions: first command, total wall time
        old, fault = read_board(previous)
        if fault:
            console.print(f"{fault}: its wall time and command are not carried over", soft_wrap=True, markup=False)
        elif old["meta"]["budget"] == budget.name:
            meta["wall_time_s"] += float(old["meta"]["wall_time_s"])
            meta["resumed_with"] = command
            meta["command"] = old["meta"].get("command", command)
    return report(evals, trains, meta, out)


def cap_workers(workers: int, jobs: int) -> tuple[int, str | None]:
    """(the workers worth starting for ``jobs`` jobs, a note saying why when that is fewer than
    ``workers``): at most one per CPU this process may use and one per job, at least one."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = max(1, min(workers, cpus, jobs))
    if n == workers:
        return n, None
    return n, f"--workers {workers} capped to {n}: {cpus} CPU(s) here, at most {jobs} job(s) to run at once"


# ---------------------------------------------------------------------------- report
def report(evals: list[dict], trains: list[dict], meta: dict, out: Path, figures: Path | None = None) -> dict:
    """Write leaderboard.json, leaderboard.md and the figures from the job results."""
    rows = [
        {
            "agent": r["job"]["agent"],
            "task": r["job"]["task"],
            "seed": r["job"]["seed"],
            **{k: r.get(k) for k in ROW_KEYS},
        }
        for r in evals
        if r["status"] == "ok"
    ]
    skipped = [
        {
            "id": r["id"],
            "agent": r["job"]["agent"],
            "task": r["job"]["task"],
            "seed": r["job"]["seed"],
            "status": r["status"],
            "reason": r.get("reason", ""),
        }
        for r in evals
        if r["status"] != "ok"
    ]
    failed = [
        {"id": r["id"], "status": r["status"], "reason": r.get("reason", "")}
        for r in [*trains, *evals]
        if r["status"] != "ok"
    ]
    fig_dir = figures or out / "figures"
    remove_figures(fig_dir)  # the earlier run's figures, never a file the leaderboard did not write
    figs = make_figures(out, rows, trains, fig_dir)
    trainings = [
        {
            "id": r["id"],
            "algo": r["job"]["algo"],
            "env_id": r["job"]["env_id"],
            "seed": r["job"]["seed"],
            "num_timesteps": r["num_timesteps"],
            "wall_time_s": r["wall_time_s"],
            "restarts": r.get("restarts", []),
        }
        for r in trains
        if r["status"] == "ok"
    ]
    data = {
        "rows": rows,
        "cells": aggregate_cells(rows),
        "skipped": skipped,
        "failed": failed,
        "trainings": trainings,
        "meta": meta,
    }
    data["figures"] = figs
    write_json_atomic(out / "leaderboard.json", data)
    write_json_atomic(fig_dir / FIGURE_MANIFEST, {"files": figure_files(figs)})
    (out / "leaderboard.md").write_text(render_markdown(data, fig_dir.name))
    (out / "leaderboard.html").write_text(render_html(data, fig_dir.name))
    return data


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

    for algo in RL_ALGOS:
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
        "",
        "## Evaluation protocol",
        "",
        "- Deterministic policies (SB3 `predict(deterministic=True)`; the classical agents are deterministic).",
        f"- The same env seed ({EVAL_SEED}) and references for every agent, each in its own action mode (RL policies in "
        "the one they were trained in, the classical agents in `rate`); the paper tasks are fixed references; "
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
        "drawn anew every episode), the setting meant for the harder worlds; `sac:task` on the evaluated paper task "
        "itself. "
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
        "from the measured link angles; `nn-mpc-adaptive` and `ik-bc-adaptive` read none of the drawn parameters and learn "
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
            "Learning curves (training episodes, with exploration):",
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


def _target_lines(cells: dict, agents: list[str], budget: str) -> list[str]:
    rl = [a for a in agents if a.partition(":")[0] in RL_ALGOS]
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
        "[rl_tuning_accel.md](rl_tuning_accel.md), from `python -m agents.rl.sweep`. The RL track has not been "
        "tuned as one MDP yet."
    )
    return out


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
        help="agents to run (default: the budget's list). NAME or, for ppo/sac/td3, NAME:VARIANT with VARIANT "
        "budget (train at the budget on CDRA-Track-v0, the default), shipped (agents/rl/checkpoints), task "
        "(train on the evaluated paper task) or rand (train at the budget on CDRA-Track-Randomized-v0). "
        "An agent from outside the project: MODULE:FACTORY (MODULE importable, e.g. on PYTHONPATH; FACTORY() "
        "returns a callable obs -> action, an SB3 model or an object with reset(env) and act(obs, info); an "
        "action_mode attribute picks the env's mode, default rate), or the path of a stable-baselines3 model "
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


# ---------------------------------------------------------------------------- publishing
SCOPE_KEYS = ("budget", "seeds", "agents", "tasks", "train_steps", "heldout_seeds", "heldout_duration", "max_steps")
"""The meta keys that say what a board covers: a run that differs from the published board in any
of them replaces it only with --publish-anyway."""
_STAGED = ".publish.tmp"
"""The suffix of the files a publish writes before it moves them into place (hidden: .NAME.PID.publish.tmp)."""


class PublishRefused(ValueError):
    """Publishing would replace the published board with a run that failed or covers another
    scope, and --publish-anyway was not given; ``data`` is the run's record when it ran."""

    def __init__(self, message: str, data: dict | None = None) -> None:
        super().__init__(message)
        self.data = data


def publish_refusals(meta: dict[str, Any], failed: list[dict], docs: Path) -> list[str]:
    """Why publishing a run (its meta and failed jobs) into ``docs`` needs --publish-anyway: its
    failed jobs, each way its scope (SCOPE_KEYS) differs from the published board's
    (docs/leaderboard/leaderboard.json), a published board that is unreadable. Empty: it may."""
    reasons = []
    if failed:
        reasons.append(f"{len(failed)} job(s) did not finish ok ({_names([f['id'] for f in failed], 3)})")
    path = docs / "leaderboard" / "leaderboard.json"
    if not path.exists():
        return reasons
    old, fault = read_board(path)
    if fault:
        return [*reasons, f"the published board is not a valid record ({fault})"]
    old_meta = old["meta"]
    for key in SCOPE_KEYS:
        a, b = old_meta.get(key), meta.get(key)
        if key in ("agents", "tasks"):
            gone = [x for x in a if x not in b]
            new = [x for x in b if x not in a]
            if gone:
                subs = old_meta.get("merged") if isinstance(old_meta.get("merged"), list) else []
                merged = [x for x in gone if x in {m.get("agent") for m in subs if isinstance(m, dict)}]
                note = f"; merged by benchmarks.submit: {_names(merged)}, merge them again after" if merged else ""
                reasons.append(f"it lacks {len(gone)} of the published board's {key} ({_names(gone)}{note})")
            if new:
                reasons.append(f"{key} not on the published board ({_names(new)})")
        elif a != b and (key == "budget" or old_meta["budget"] == meta["budget"]):
            reasons.append(f"{key} {b!r} where the published board has {a!r}")
    return reasons


def _names(names: list[str], most: int = 6) -> str:
    return ", ".join(names[:most]) + (", ..." if len(names) > most else "")


def _summary(data: dict) -> str:
    meta = data["meta"]
    return (
        f"{meta['budget']} budget, {meta['seeds']} seed(s), {len(meta['agents'])} agent(s), {len(meta['tasks'])} "
        f"task(s), {len(data['rows'])} result(s), {len(data['failed'])} failed job(s), {meta['date']}, "
        f"git {meta['git_revision'][:12]}"
    )


def _stage(final: Path, write) -> Path:
    tmp = final.with_name(f".{final.name}.{os.getpid()}{_STAGED}")
    write(tmp)
    return tmp


def install_board(docs: Path, data: dict[str, Any], figures: dict[str, Path], final: list[str]) -> list[str]:
    """Write the board ``data`` into ``docs``: the ``figures`` (name -> file to copy) into
    docs/leaderboard/, its leaderboard.json, leaderboard.md, leaderboard.html and reproduction.md.
    Every file is written beside its place first and then moved there (os.replace), the figures
    before the pages that show them; the figures of the earlier board not in ``final`` (the figure
    names the board ends with) are removed last. Returns the earlier board's figure names."""
    from benchmarks.reproduction import render_page as render_reproduction

    target = docs / "leaderboard"
    for d in (docs, target):  # what a killed publish or merge staged
        for tmp in d.glob(f".*{_STAGED}"):
            tmp.unlink()
    earlier = our_figures(target)
    staged: dict[Path, Path] = {}
    try:
        target.mkdir(parents=True, exist_ok=True)
        for name, source in figures.items():
            staged[target / name] = _stage(target / name, lambda t, f=source: shutil.copy2(f, t))
        pages = {
            target / "leaderboard.json": json.dumps(data, indent=1, allow_nan=True),
            docs / "leaderboard.md": render_markdown(data, target.name),
            docs / "leaderboard.html": render_html(data, target.name),
            docs / "reproduction.md": render_reproduction(docs, data),
        }
        for path, text in pages.items():
            staged[path] = _stage(path, lambda t, text=text: t.write_text(text))
        # a kill from here on leaves every figure listed: the next publish removes the unused ones
        write_json_atomic(target / FIGURE_MANIFEST, {"files": sorted({*earlier, *final})})
        for path, tmp in staged.items():
            os.replace(tmp, path)
    finally:
        for tmp in staged.values():
            tmp.unlink(missing_ok=True)
    for name in sorted(set(earlier) - set(final)):
        (target / name).unlink(missing_ok=True)
    write_json_atomic(target / FIGURE_MANIFEST, {"files": sorted(final)})
    return earlier


def publish(out: Path, docs: Path = REPO / "docs", anyway: bool = False) -> list[str]:
    """Copy a finished run into docs/: leaderboard.md and leaderboard.html (figure links rewritten)
    with their figures in docs/leaderboard/ (replacing the figures an earlier publish put there, no
    other file), then regenerate docs/reproduction.md. Returns the lines saying what it replaced.

    PublishRefused, before anything in ``docs`` is touched, when ``publish_refusals`` finds a
    reason and not ``anyway``; ValueError naming the file when the run's record is not valid.
    Every file is written beside its place first and then moved there (os.replace), the new
    figures before the pages that show them, the old figures removed last: a publish killed
    while writing leaves the published pages and data as they were (``install_board``)."""
    data, fault = read_board(out / "leaderboard.json")
    if fault:
        raise ValueError(f"nothing published: {fault}")
    target = docs / "leaderboard"
    published = target / "leaderboard.json"
    reasons = publish_refusals(data["meta"], data["failed"], docs)
    if reasons and not anyway:
        raise PublishRefused(
            f"not published into {docs}: " + "; ".join(reasons) + ". The published board stays as it was; "
            "--publish-anyway publishes this run all the same (rerunning the failed jobs is --resume)",
            data,
        )
    old, old_fault = read_board(published) if published.exists() else (None, "no earlier board")
    names = our_figures(out / "figures")
    absent = [n for n in names if not (out / "figures" / n).is_file()]
    if absent:
        raise ValueError(f"nothing published: {out / 'figures'} lists {absent[0]}, which is not there")
    earlier = install_board(docs, data, {n: out / "figures" / n for n in names}, names)
    lines = [
        f"published {out} into {docs} ({_summary(data)}), replacing "
        + (f"the board of {_summary(old)}" if old else old_fault)
        + f"; {len(names)} figure(s) written, {len(set(earlier) - set(names))} removed"
    ]
    lines += [f"published despite: {r}" for r in reasons]
    return lines


if __name__ == "__main__":
    raise SystemExit(main())
