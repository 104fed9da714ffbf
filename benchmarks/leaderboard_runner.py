"""The leaderboard's runner: a run's output dir, its jobs run and stored, and its report.

``run`` plans the run (``benchmarks.leaderboard_plan.plan``), checks and locks ``--out`` (one run
at a time per dir: ``lock_out``), clears what an earlier run of the leaderboard wrote there or,
with ``resume``, keeps the finished jobs whose stored spec and result are still valid
(``load_done``, ``reusable``), hands the jobs to a process pool, a thread or Ray (``execute``:
every result stored the moment it arrives, ``DIR/jobs/<id>.json``), the trainings before the
evaluations that need them, and writes the record and its pages (``report``: leaderboard.json,
leaderboard.md, leaderboard.html, figures); with ``publish_to`` it then publishes the run, still
holding the lock (``benchmarks.leaderboard_publish``). The CLI is ``benchmarks.leaderboard``.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import re
import shutil
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from benchmarks.jobs import (
    MODEL_SPEC,
    die_with_parent,
    is_model_dir,
    job_id,
    read_episode,
    result_fault,
    run_job,
    spec_diff,
    write_json_atomic,
)
from benchmarks.leaderboard_plan import TASKS, Budget, EvalJob, Job, TrainJob, budget_scope, plan, rl_track
from benchmarks.leaderboard_publish import PublishRefused, publish, publish_refusals
from benchmarks.leaderboard_record import ROW_KEYS, aggregate_cells, read_board
from benchmarks.reports.leaderboard import (
    FIGURE_MANIFEST,
    figure_files,
    make_figures,
    remove_figures,
    render_markdown,
)
from benchmarks.reports.leaderboard_html import copy_assets, render_html
from cdra_gym.provenance import git_revision

if TYPE_CHECKING:
    from rich.progress import Progress

REPO = Path(__file__).resolve().parents[1]
LOCK_NAME = ".leaderboard.lock"
"""The lock file in --out that one run at a time holds (fcntl.flock; the holder's pid inside)."""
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
def lock_out(out: Path) -> Iterator[None]:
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


def clear_previous(out: Path, train_jobs: list[TrainJob]) -> None:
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
    train_jobs: list[TrainJob],
    eval_jobs: list[EvalJob],
    done: dict[str, dict],
    faults: dict[str, str] | None = None,
) -> tuple[dict[str, dict], dict[str, str]]:
    """(results to reuse by id, reason by id of the finished jobs to rerun) for --resume: a finished
    job is reused only if its stored spec is the planned one (every key but where it reported
    progress), a training only with its model in place, an evaluation only with its training reused;
    a stored result in ``faults`` (``load_done``'s, by id) is rerun with its fault as the reason."""
    reused: dict[str, dict] = {}
    rerun: dict[str, str] = {}
    faults = faults or {}

    def stored(job: TrainJob | EvalJob) -> dict | None:
        """The job's stored result if nothing so far forbids its reuse (else the reason goes to rerun)."""
        jid = job_id(job)
        if jid in faults:
            rerun[jid] = faults[jid]
        elif jid in done:
            diff = spec_diff(done[jid].get("job"), job)
            if not diff:
                return done[jid]
            rerun[jid] = f"spec changed ({', '.join(diff)})"
        return None

    for job in train_jobs:
        if (res := stored(job)) is None:
            continue
        if not (Path(job["dir"]) / "model.zip").exists() or not (Path(job["dir"]) / MODEL_SPEC).exists():
            rerun[job_id(job)] = f"no model in {job['dir']}"
        else:
            reused[job_id(job)] = {**res, "dir": job["dir"]}
    for job in eval_jobs:
        if (res := stored(job)) is None:
            continue
        if job.get("needs") and job["needs"] not in reused:
            rerun[job_id(job)] = f"its training {job['needs']} runs again"
        else:
            reused[job_id(job)] = res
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
def _executor(
    backend: str, workers: int, ray_address: str | None
) -> tuple[Callable[[Job], cf.Future], Callable[[], None]]:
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


def execute(
    jobs: Sequence[Job],
    submit: Callable[[Job], cf.Future],
    out: Path,
    progress: Progress,
    label: str,
    revision: str = "unknown",
) -> dict[str, dict]:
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
    train_jobs: list[TrainJob],
    eval_jobs: list[EvalJob],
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

    def which(r: dict) -> dict:  # an evaluation's agent, task and seed
        return {k: r["job"][k] for k in ("agent", "task", "seed")}

    def outcome(r: dict) -> dict:  # how a job that did not finish ok ended
        return {"status": r["status"], "reason": r.get("reason", "")}

    rows = [{**which(r), **{k: r.get(k) for k in ROW_KEYS}} for r in evals if r["status"] == "ok"]
    skipped = [{"id": r["id"], **which(r), **outcome(r)} for r in evals if r["status"] != "ok"]
    failed = [{"id": r["id"], **outcome(r)} for r in [*trains, *evals] if r["status"] != "ok"]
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
    copy_assets(out)
    return data
