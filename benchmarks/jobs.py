"""Leaderboard jobs: train one RL baseline, or evaluate one agent on one task. Each job is a plain
dict in and a plain dict out (picklable, so a process pool or a Ray task can run it).

Evaluation protocol (stated in every leaderboard.md): deterministic policies; every agent meets
the same env seed and the same references, in its own action mode (an RL policy, residual ones too,
in the one it was trained in, the classical agents in "rate"); metrics from ``info`` through ``cdra_gym.evaluation``
(MSE in m^2 as the paper's Eq. 3 over both coordinates, RMSE and max error in mm, controller time
per step in ms).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import sys
import threading
import time
import traceback
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.common import LEARNERS

TRAIN_ENV = "CDRA-Track-v0"
RAND_TRAIN_ENV = "CDRA-Track-Randomized-v0"


SAFETY_KEYS = ("time_on_stop_s", "time_slack_s", "time_at_slip_s")
"""Per episode: time with a joint on its stop, with a cable slack, with a cable at its slip tension."""
VARIANTS = ("budget", "shipped", "task", "rand", "world")
"""How an RL agent gets its policy: trained at the budget on CDRA-Track-v0 ("budget", the default),
the checkpoint shipped in agents/rl/checkpoints ("shipped"), trained at the budget on the evaluated
paper task itself ("task", the second, labelled setting), trained at the budget on
CDRA-Track-Randomized-v0 ("rand": random references on a plant drawn anew every episode, the
setting that suits the harder worlds), or trained at the budget on the evaluated world's own
random references ("world": CDRA-Track-Horizontal-v0 for the horizontal tasks and so on; in the
paper's world and the Randomized one that is the training of "budget" and of "rand", run once)."""


def world_train_env(task: str) -> str:
    """The env id a ``world`` variant trains on for ``task``: the Track env of the task's world."""
    from cdra_gym.envs.presets import env_id
    from cdra_gym.evaluation import TASK_WORLDS

    return env_id("Track", TASK_WORLDS[task][1])


# ---------------------------------------------------------------------------- file helpers
def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to a temporary file beside ``path``, then os.replace it (never half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=True))
    os.replace(tmp, path)


# ---------------------------------------------------------------------------- job specifications
VOLATILE_KEYS = ("progress",)
"""Job keys that are not part of what a job computes (where it reports its progress)."""
PATH_KEYS = ("dir", "model_dir")
"""Job keys naming where a model lives: derived from the rest of the spec and --out."""
MODEL_SPEC = "leaderboard_job.json"
"""The train job spec, written into the model dir it trains (what the dir holds, and that it is ours)."""


def job_spec(job: dict[str, Any]) -> dict[str, Any]:
    """What a job computes, as JSON would store it: the job without VOLATILE_KEYS."""
    return json.loads(json.dumps({k: v for k, v in job.items() if k not in VOLATILE_KEYS}))


def spec_diff(stored: dict[str, Any] | None, planned: dict[str, Any]) -> list[str]:
    """The keys in which two job specs differ (model paths ignored: they follow from the rest)."""
    a = job_spec(stored) if isinstance(stored, dict) else {}
    b = job_spec(planned)
    return sorted(k for k in set(a) | set(b) if k not in PATH_KEYS and a.get(k) != b.get(k))


def spec_hash(job: dict[str, Any]) -> str:
    """A short hash of a job's spec (model paths left out): part of a model dir's name."""
    spec = {k: v for k, v in job_spec(job).items() if k not in PATH_KEYS}
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:8]


# ---------------------------------------------------------------------------- pool workers
def die_with_parent(parent_pid: int) -> None:
    """Pool initializer: end this worker as soon as ``parent_pid`` (the leaderboard) dies, even by
    SIGKILL. On Linux the kernel sends SIGKILL (prctl PR_SET_PDEATHSIG); everywhere a daemon thread
    polls the parent pid every second and exits when the worker has been re-parented."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass  # the polling thread below still ends the worker
    if os.getppid() != parent_pid:  # the parent died before the death signal was set
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="watch-parent", daemon=True).start()


def _watch_parent(parent_pid: int, interval: float = 1.0) -> None:
    while os.getppid() == parent_pid:
        time.sleep(interval)
    os._exit(1)


# ---------------------------------------------------------------------------- jobs
def file_safe(name: str) -> str:
    """``name`` (an agent spec: ``sac:rand``, ``my_pkg.agent:make``, ``models/mine.zip``) as part of a
    file name: every character but letters, digits, ``.``, ``_`` and ``-`` becomes ``-``."""
    return re.sub(r"[^A-Za-z0-9._-]", "-", name)


def job_id(job: dict[str, Any]) -> str:
    """A file-name-safe unique id of a job."""
    if job["kind"] == "train":
        return f"train__{job['algo']}__{job['env_id']}__s{job['seed']}"
    return f"eval__{file_safe(job['agent'])}__{job['task']}__s{job['seed']}"


# ---------------------------------------------------------------------------- outside agents
_FACTORY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$")


def outside_kind(spec: str) -> str | None:
    """Whether an agent spec names an agent from outside the project: ``"factory"`` for
    ``module:factory`` (the module importable, ``factory()`` returning a policy of
    ``cdra_gym.evaluation.as_agent``), ``"sb3"`` for the path of a stable-baselines3 model (``.zip``),
    ``"zoo"`` for an rl-baselines3-zoo run directory (``LOG/ALGO/ENV_N``, evaluated in its recipe's
    action mode and wrappers: ``agents.rl.policy.zoo_config``); None for the built-in names
    (``agents.REGISTRY``, with their RL variants)."""
    import agents
    from agents.rl.policy import zoo_run

    if spec.endswith(".zip"):
        return "sb3"
    if zoo_run(spec) is not None:
        return "zoo"
    if _FACTORY.match(spec) and spec.partition(":")[0] not in agents.REGISTRY:
        return "factory"
    return None


def sb3_class(path: Path) -> type:
    """The stable-baselines3 algorithm class that saved the model at ``path`` (from the policy class
    recorded in the zip's ``data``); ValueError when it names none of SB3's algorithms."""
    import zipfile

    import stable_baselines3

    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path} is not a stable-baselines3 model zip ({type(exc).__name__}: {exc})") from exc
    module = str((data.get("policy_class") or {}).get("__module__", ""))  # stable_baselines3.sac.policies
    parts = module.split(".")
    algo = parts[1].upper() if len(parts) > 2 and parts[0] == "stable_baselines3" else ""
    if not hasattr(stable_baselines3, algo):
        raise ValueError(f"{path}: cannot tell its stable-baselines3 algorithm (policy module {module!r})")
    return getattr(stable_baselines3, algo)


def load_outside(spec: str) -> Any:
    """The policy an outside agent spec names (see ``outside_kind``): ``factory()`` of the module, or
    the SB3 model loaded on the CPU. ImportError / FileNotFoundError / ValueError saying what is wrong."""
    import importlib

    kind = outside_kind(spec)
    if kind == "sb3":
        path = Path(spec)
        if not path.is_file():
            raise FileNotFoundError(f"no stable-baselines3 model at {path}")
        return sb3_class(path).load(path, device="cpu")
    if kind == "zoo":
        from agents.rl.policy import zoo_config
        from agents.rl.residual import load_policy

        _, meta = zoo_config(spec)
        return load_policy(meta["config"]["algo"], spec, name=spec)  # a residual run with its base
    if kind != "factory":
        raise ValueError(f"{spec!r} is not an outside agent (module:factory, an rl-zoo run directory or a model .zip)")
    module, _, attr = spec.partition(":")
    factory = getattr(importlib.import_module(module), attr, None)
    if not callable(factory):
        raise ValueError(f"{module} has no callable {attr!r} (--agents {spec})")
    return factory()


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Run a train or eval job; never raises: a failure comes back as status "skipped" (the agent's
    module or checkpoint is missing) or "error" (anything else), with the reason."""
    t0 = time.perf_counter()
    try:
        result = _train(job) if job["kind"] == "train" else _evaluate(job)
        result["status"] = "ok"
    except (ImportError, FileNotFoundError) as exc:  # the agent's module, model or checkpoint is absent
        result = {"status": "skipped", "reason": f"{type(exc).__name__}: {exc}"}
    except Exception as exc:  # a job's failure must not stop the others; it is reported in the table
        result = {"status": "error", "reason": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    result.update(job=job, id=job_id(job), job_wall_time_s=time.perf_counter() - t0)
    if result["status"] == "ok":  # what --resume would refuse to reuse is not a result either
        fault = result_fault(result) or (episode_fault(result["episode"]) if "episode" in result else None)
        if fault:
            result.update(status="error", reason=f"ValueError: the job's result is invalid: {fault}")
    if job.get("progress"):
        Path(job["progress"]).unlink(missing_ok=True)
    return result


ATTEMPT = "attempt.json"
"""In a model dir while it trains: the steps and wall time of the attempt so far, and the earlier
attempts discarded (what a restart records)."""


def _train(job: dict[str, Any]) -> dict[str, Any]:
    """Train the job's model from scratch, or reuse the finished one its dir holds. A training that
    was interrupted is never resumed (SB3 does not save the envs' and the exploration's random
    state, so a resumed run is not the run it continues): its dir is emptied and the training runs
    again, the discarded attempt recorded in ``restarts`` and its wall time counted."""
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.rl.train import finished_run, train

    progress = Path(job["progress"]) if job.get("progress") else None
    claim_model_dir(job)
    out = Path(job["dir"])
    meta = finished_run(out, job["steps"])
    if meta is None:
        restarts = discard_attempt(out)
        t0 = time.perf_counter()

        class Report(BaseCallback):
            def _on_step(self) -> bool:
                if self.num_timesteps % 500 < self.training_env.num_envs:
                    done = {"done": self.num_timesteps, "total": job["steps"]}
                    if progress is not None:
                        write_json_atomic(progress, done)
                    attempt = {"steps": self.num_timesteps, "wall_time_s": time.perf_counter() - t0}
                    write_json_atomic(out / ATTEMPT, {**attempt, "restarts": restarts})
                return True

        meta = train(
            job["algo"],
            job["env_id"],
            job["steps"],
            job["seed"],
            out,
            progress_bar=False,
            checkpoint_freq=max(job["steps"] // 4, 1000),
            overrides=job.get("overrides") or None,
            extra_callbacks=[Report()],
            restarts=restarts,
        )
        (out / ATTEMPT).unlink(missing_ok=True)
    return {
        "num_timesteps": meta["num_timesteps"],
        "wall_time_s": meta["wall_time_s"],
        "dir": job["dir"],
        "restarts": meta.get("restarts", []),
    }


def discard_attempt(out: Path) -> list[dict[str, Any]]:
    """Empty a model dir of an unfinished training (its spec file kept) and return the attempts
    discarded so far, this one last: steps reached and wall time (from ``ATTEMPT``; an attempt that
    died before its first report counts 0 of both)."""
    leftovers = [f for f in out.iterdir() if f.name != MODEL_SPEC] if out.is_dir() else []
    if not leftovers:
        return []
    try:
        attempt = json.loads((out / ATTEMPT).read_text())
        restarts = [
            *attempt.get("restarts", []),
            {"steps": int(attempt["steps"]), "wall_time_s": float(attempt["wall_time_s"])},
        ]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        restarts = [{"steps": 0, "wall_time_s": 0.0}]
    for f in leftovers:
        shutil.rmtree(f) if f.is_dir() and not f.is_symlink() else f.unlink()
    return restarts


def claim_model_dir(job: dict[str, Any]) -> None:
    """Write the train job's spec into its model dir (MODEL_SPEC); ValueError when the dir holds
    another spec's model or files the leaderboard did not write (never trained over)."""
    out = Path(job["dir"])
    marker = out / MODEL_SPEC
    spec = job_spec(job)
    if marker.exists():
        try:
            old = json.loads(marker.read_text())
        except ValueError:
            old = None
        diff = spec_diff(old, spec)
        if diff:
            raise ValueError(f"{out} holds a model of another spec (differs in {', '.join(diff)}); move it away")
    elif out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} is not empty and was not written by the leaderboard (no {MODEL_SPEC}); move it away")
    write_json_atomic(marker, spec)


def is_model_dir(path: Path) -> bool:
    """Whether ``path`` is a model dir of the leaderboard (holds MODEL_SPEC, or, from before it
    existed, the config.json of agents.rl.train)."""
    if (path / MODEL_SPEC).is_file():
        return True
    try:
        meta = json.loads((path / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and isinstance(meta.get("config"), dict) and "timesteps" in meta


def _make_agent(job: dict[str, Any]):
    import agents

    if outside_kind(job["agent"]):
        return load_outside(job["agent"])
    name, _, variant = job["agent"].partition(":")
    if name in LEARNERS:
        variant = variant or "budget"
        if variant == "shipped":
            return agents.make(name, label=job["agent"])
        return agents.make(name, path=job["model_dir"], label=job["agent"])
    if variant:
        raise ValueError(f"agent {name!r} has no variant {variant!r} (only RL agents do: {', '.join(VARIANTS)})")
    return agents.make(name)


def _evaluate(job: dict[str, Any]) -> dict[str, Any]:
    from cdra_gym.evaluation import Suite, run_task

    agent = _make_agent(job)
    progress = Path(job["progress"]) if job.get("progress") else None

    def report(done: int, total: int) -> None:
        if progress is not None and done % 200 == 0:
            write_json_atomic(progress, {"done": done, "total": total})

    suite = Suite(
        "job",
        heldout_seeds=tuple(job.get("heldout_seeds") or ()),
        heldout_duration=float(job.get("heldout_duration") or 0.0),
        max_steps=job.get("max_steps"),
    )
    metrics, episodes = run_task(agent, job["task"], suite=suite, on_step=report)
    for key in ("task", "suite", "episodes", "env_id"):
        metrics.pop(key)
    metrics["training_steps"] = int(getattr(agent, "training_steps", 0))
    metrics["training_wall_time_s"] = float(getattr(agent, "training_wall_time_s", 0.0))
    ep = episodes[0]  # the figures show the first episode of a job
    metrics["episode"] = {
        "time": ep.time.tolist(),
        "ee_pos": ep.ee_pos.tolist(),
        "ref_pos": ep.ref_pos.tolist(),
        "pulley_angles": ep.pulley_angles.tolist(),
    }
    return metrics


# ---------------------------------------------------------------------------- stored results
NONNEG_FLOAT_KEYS = {
    "eval": ("mse", "rmse_mm", "max_error_mm", "ms_per_step", "ms_per_step_p99", "training_wall_time_s"),
    "train": ("wall_time_s",),
}
"""Per job kind: the numbers of an ok result that must be finite and >= 0."""
NONNEG_INT_KEYS = {"eval": ("steps", "training_steps"), "train": ("num_timesteps",)}
"""Per job kind: the counts of an ok result (ints >= 0)."""
EPISODE_COLUMNS = {"time": 1, "ee_pos": 2, "ref_pos": 2, "pulley_angles": 3}
"""The arrays of a stored episode (episodes/<id>.npz) and their columns (1: a vector)."""


def number_fault(value: Any, integer: bool = False) -> str | None:
    """Why ``value`` is not a finite number >= 0 (an int >= 0 with ``integer``); None if it is."""
    if integer:
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
        return None if ok else f"{value!r}, not an int >= 0"
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0
    return None if ok else f"{value!r}, not a finite number >= 0"


def metrics_fault(metrics: Mapping[str, Any], kind: str) -> str | None:
    """What is wrong with the metrics of an ok ``kind`` job result (or a leaderboard row of an
    eval): a required key missing, a number not finite and >= 0, a count not an int >= 0, a safety
    time (optional: absent or None where its flag was not recorded) negative; None if nothing."""
    for key in (*NONNEG_FLOAT_KEYS[kind], *NONNEG_INT_KEYS[kind]):
        if key not in metrics:
            return f"no {key!r}"
        fault = number_fault(metrics[key], integer=key in NONNEG_INT_KEYS[kind])
        if fault:
            return f"{key} is {fault}"
    if kind == "eval":
        if not isinstance(metrics.get("action_mode"), str):
            return f"action_mode is {metrics.get('action_mode')!r}, not a string"
        for key in SAFETY_KEYS:
            fault = None if metrics.get(key) is None else number_fault(metrics[key])
            if fault:
                return f"{key} is {fault}"
    return None


def result_fault(res: Any) -> str | None:
    """What is wrong with an ok job result as ``run_job`` returns it and ``DIR/jobs/<id>.json``
    stores it (None: nothing): its status, its job spec and id, the metrics of its kind."""
    if not isinstance(res, dict):
        return f"a JSON {type(res).__name__}, not a job result"
    if res.get("status") != "ok":
        return f"status is {res.get('status')!r}, not 'ok'"
    job = res.get("job")
    if not isinstance(job, dict) or job.get("kind") not in NONNEG_FLOAT_KEYS:
        return "no job spec of kind 'train' or 'eval'"
    try:
        jid = job_id(job)
    except (KeyError, TypeError, AttributeError):
        return "its job spec lacks the fields that name a job"
    if res.get("id") != jid:
        return f"id {res.get('id')!r} is not its job's id {jid!r}"
    for key in ("job_wall_time_s",):
        fault = number_fault(res.get(key))
        if fault:
            return f"{key} is {fault}"
    if not isinstance(res.get("git_revision", ""), str):
        return f"git_revision is {res['git_revision']!r}, not a string"
    if job["kind"] == "train":
        if not isinstance(res.get("dir"), str):
            return f"dir is {res.get('dir')!r}, not a path"
        restarts = res.get("restarts", [])
        if not isinstance(restarts, list) or any(
            not isinstance(r, dict) or number_fault(r.get("steps"), integer=True) or number_fault(r.get("wall_time_s"))
            for r in restarts
        ):
            return f"restarts is {restarts!r}, not a list of {{steps, wall_time_s}}"
    return metrics_fault(res, job["kind"])


def episode_fault(episode: Mapping[str, Any]) -> str | None:
    """What is wrong with an episode record (EPISODE_COLUMNS: finite float arrays of one length,
    at least the start); None if nothing."""
    length = None
    for key, cols in EPISODE_COLUMNS.items():
        if key not in episode:
            return f"no {key!r}"
        try:
            a = np.asarray(episode[key], dtype=float)
        except (TypeError, ValueError):
            return f"{key} is not numeric"
        shape = (a.shape[0],) if cols == 1 else (a.shape[0], cols)
        if a.ndim != len(shape) or a.shape != shape or a.shape[0] < 1:
            return f"{key} has shape {a.shape}, not (steps + 1{'' if cols == 1 else f', {cols}'})"
        if not np.isfinite(a).all():
            return f"{key} is not finite"
        if length is not None and a.shape[0] != length:
            return f"{key} has {a.shape[0]} rows, time has {length}"
        length = a.shape[0]
    return None


def read_episode(path: Path) -> tuple[dict[str, np.ndarray] | None, str | None]:
    """(the arrays, None) of a stored episode ``path``, or (None, what is wrong with it)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            episode = {k: z[k] for k in z.files}
    except FileNotFoundError:
        return None, f"its episode {path} is missing"
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        return None, f"its episode {path} is unreadable ({type(exc).__name__}: {exc})"
    fault = episode_fault(episode)
    return (None, f"its episode {path}: {fault}") if fault else (episode, None)
