"""Train a stable-baselines3 baseline on a CDRA env.

    python -m agents.rl.train --algo sac --env CDRA-Track-v0 --out runs/sac

trains the recipe of ``agents/rl/hyperparams/sac.yml`` for that env id, the same file rl-zoo reads
(its ``n_timesteps``; ``--timesteps`` and ``--seed``, default 0, override them), on the batched
plant. ``--algo residual-sac`` trains SAC's correction on top of a base controller
(``agents.rl.residual``) with the recipe of ``agents/rl/hyperparams/residual-sac.yml``, on the
batched plant too (``agents.rl.residual.VecResidualAction``: the base runs in Python, arm by arm).

Writes into ``--out``: ``model.zip`` (the final policy), ``config.json`` (the resolved config, seed,
git revision, package versions, steps and wall time), ``learning_curve.csv`` (per training env and
each CURVE_WINDOW steps of its episode: timesteps, mean tracking error in mm, return), ``checkpoints/`` (model and replay buffer every
``--checkpoint-freq`` steps, for ``--resume``; each written atomically, and one that does not load is
skipped with a warning), ``tb/`` (TensorBoard) and ``monitor/`` (SB3 Monitor CSVs).

``--resume`` continues a run from its newest checkpoint, but not bit for bit: SB3 saves neither the
envs' nor the exploration's random state, so a resumed run is another sample of the same recipe.
The leaderboard therefore never resumes a training: it retrains an interrupted one from scratch
and records the restart (``benchmarks.jobs``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.common import (
    LEARNERS,
    algo_class,
    load_config,
    load_recipe,
    make_train_env,
    sb3_kwargs,
)
from cdra_gym.provenance import git_revision

CURVE_COLUMNS = ("timesteps", "mean_error_mm", "return", "length", "wall_time_s")
"""The columns of learning_curve.csv: one row per training env and stretch of its episode (``length``
steps: CURVE_WINDOW, or fewer where the episode ended first)."""
CURVE_WINDOW = 250
"""Env steps (1.25 s) of one training env that one learning-curve row covers at most: a row also ends
with its episode, so that curves of short and long training references have rows alike."""
_CKPT = re.compile(r"rl_model_(\d+)_steps\.zip$")
_TMP_PREFIX = ".tmp-"
"""Temporary files of an atomic save start with it (never a checkpoint name)."""


def _callbacks(out: Path, checkpoint_freq: int, n_envs: int, prior_wall: float):
    from stable_baselines3.common.callbacks import BaseCallback

    class LearningCurve(BaseCallback):
        """Per training env and CURVE_WINDOW steps of its episode (fewer at the episode's end): the mean
        tracking error (mm) and the return over them, to CSV and TensorBoard."""

        def __init__(self, path: Path, prior_wall: float) -> None:
            super().__init__()
            self.path = path
            self._t0 = time.perf_counter() - prior_wall
            self._sum = np.zeros(n_envs)
            self._n = np.zeros(n_envs)
            self._ret = np.zeros(n_envs)

        def _on_training_start(self) -> None:
            new = not self.path.exists()
            self._file = open(self.path, "a", newline="")  # noqa: SIM115 (closed in _on_training_end)
            self._csv = csv.writer(self._file)
            if new:
                self._csv.writerow(CURVE_COLUMNS)

        def _on_step(self) -> bool:
            for i, (info, done) in enumerate(zip(self.locals["infos"], self.locals["dones"], strict=True)):
                self._sum[i] += info["tracking_error"]
                self._n[i] += 1
                self._ret[i] += float(self.locals["rewards"][i])
                if done or self._n[i] >= CURVE_WINDOW:
                    err_mm = 1e3 * self._sum[i] / max(self._n[i], 1)
                    wall = time.perf_counter() - self._t0
                    row = [self.num_timesteps, f"{err_mm:.4f}", f"{self._ret[i]:.4f}", int(self._n[i]), f"{wall:.1f}"]
                    self._csv.writerow(row)
                    self._file.flush()
                    self.logger.record_mean("rollout/ep_track_error_mm", err_mm)
                    self._sum[i] = self._n[i] = self._ret[i] = 0.0
            return True

        def _on_training_end(self) -> None:
            self._file.close()

    class Checkpoint(BaseCallback):
        """Model (kept) and replay buffer (only the newest: ~100 MB each) every ``every`` steps."""

        def __init__(self, every: int) -> None:
            super().__init__()
            self.every = every
            self._next = None

        def _on_step(self) -> bool:
            if self._next is None:
                self._next = (self.num_timesteps // self.every + 1) * self.every
            if self.num_timesteps >= self._next:
                self._next += self.every
                save_checkpoint(self.model, out)
            return True

    return [LearningCurve(out / "learning_curve.csv", prior_wall), Checkpoint(max(checkpoint_freq, n_envs))]


def save_checkpoint(model, out: Path) -> Path:
    """Save model and replay buffer as checkpoints/rl_model_<steps>_steps.zip (+ buffer .pkl),
    deleting older replay buffers. Each file is written atomically (see ``_save_atomic``), so an
    interrupted save never leaves a truncated checkpoint under a checkpoint name."""
    ckpt_dir = out / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    n = int(model.num_timesteps)
    path = ckpt_dir / f"rl_model_{n}_steps.zip"
    _save_atomic(model.save, path)
    if hasattr(model, "save_replay_buffer"):
        buffer = ckpt_dir / f"rl_model_replay_buffer_{n}_steps.pkl"
        _save_atomic(model.save_replay_buffer, buffer)
        for old in ckpt_dir.glob("rl_model_replay_buffer_*_steps.pkl"):
            if old != buffer:
                old.unlink()
    return path


def _save_atomic(save, path: Path) -> None:
    """Call ``save(tmp)`` with a temporary file beside ``path`` (same suffix, so SB3 adds none;
    a name that ``latest_checkpoint`` ignores), then os.replace it onto ``path``."""
    tmp = path.with_name(f"{_TMP_PREFIX}{os.getpid()}-{path.name}")
    try:
        save(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _remove_temporaries(ckpt_dir: Path) -> None:
    """Delete what an interrupted ``_save_atomic`` left behind."""
    for tmp in ckpt_dir.glob(f"{_TMP_PREFIX}*"):
        tmp.unlink(missing_ok=True)


def latest_checkpoint(out: Path) -> tuple[Path, int] | None:
    """The newest ``checkpoints/rl_model_<steps>_steps.zip`` in ``out`` and its step count."""
    found = checkpoints(out)
    return found[0] if found else None


def checkpoints(out: Path) -> list[tuple[Path, int]]:
    """Every ``checkpoints/rl_model_<steps>_steps.zip`` in ``out`` with its step count, newest first."""
    found = [
        (int(m.group(1)), p) for p in (out / "checkpoints").glob("rl_model_*_steps.zip") if (m := _CKPT.match(p.name))
    ]
    return [(path, steps) for steps, path in sorted(found, reverse=True)]


def _warn(message: str) -> None:
    """A RuntimeWarning (on stderr under Python's default filters, in a pool worker too)."""
    warnings.warn(message, RuntimeWarning, stacklevel=3)


def _load_checkpoint(cls, env, out: Path, skipped: list[str]):
    """The newest checkpoint of ``out`` that loads (model, steps), with its replay buffer when that
    loads too; a checkpoint that fails to load is skipped for the one before it, with a warning
    naming the file (and its name added to ``skipped``). (None, None) when none loads."""
    for path, steps in checkpoints(out):
        try:
            model = cls.load(path, env=env, device="cpu")
        except Exception as exc:  # a truncated or foreign file: SB3 raises AssertionError, ValueError, ...
            _warn(f"skipping checkpoint {path}: it does not load ({type(exc).__name__}: {exc})")
            skipped.append(path.name)
            continue
        buffer = path.with_name(f"rl_model_replay_buffer_{steps}_steps.pkl")
        if hasattr(model, "load_replay_buffer"):
            if not buffer.exists():
                _warn(f"no replay buffer {buffer.name} beside {path}: resuming with an empty buffer")
            else:
                try:
                    model.load_replay_buffer(buffer)
                except Exception as exc:
                    _warn(
                        f"replay buffer {buffer} does not load ({type(exc).__name__}: {exc}): resuming with an empty buffer"
                    )
        return model, steps
    return None, None


def train(
    algo: str,
    env_id: str,
    timesteps: int | None,
    seed: int | None,
    out: Path | str,
    resume: bool = False,
    progress_bar: bool = True,
    checkpoint_freq: int = 25_000,
    hyperparams: Path | str | None = None,
    overrides: dict[str, Any] | None = None,
    verbose: int = 0,
    extra_callbacks: list | None = None,
    restarts: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Train ``algo`` (one of ``LEARNERS``) on ``env_id`` for ``timesteps`` env steps in total and
    save into ``out``; ``timesteps`` or ``seed`` None take the recipe's (``n_timesteps``, ``seed`` of the YAML entry).

    With ``resume``, continue from the newest checkpoint in ``out`` (model and replay buffer) up to
    the same total; a checkpoint that does not load (e.g. truncated) is skipped for the one before
    it, with a warning naming the file; a finished run (model.zip with that many steps) is left as
    it is. Checkpoints and model.zip are written atomically (temporary file, then os.replace).
    ``overrides`` replaces SB3 keywords of the YAML (tests use it for tiny runs); ``extra_callbacks``
    are SB3 callbacks added to the run. ``restarts`` lists earlier attempts of this run that were
    discarded (steps, wall_time_s): recorded in the metadata, their wall time counted in its
    ``wall_time_s``. Returns the metadata written to ``out/config.json``.
    """
    import torch
    from stable_baselines3.common.logger import configure

    torch.set_num_threads(1)  # 2 shared cores: one thread per process
    if timesteps is None or seed is None:
        recipe = load_recipe(algo, env_id, hyperparams, overrides)
        timesteps = recipe.n_timesteps if timesteps is None else timesteps
        seed = recipe.seed if seed is None else seed
    if timesteps < 1:
        raise ValueError(f"timesteps must be >= 1, got {timesteps}")
    out = Path(out)
    cfg = load_config(algo, env_id, hyperparams, overrides)
    meta_path = out / "config.json"
    prior_wall = 0.0
    meta = _read_meta(meta_path) if resume else None
    if meta is not None:
        if finished_run(out, timesteps) is not None:
            return meta
        prior_wall = float(meta.get("wall_time_s", 0.0))
    elif resume:
        prior_wall = _curve_wall_time(out / "learning_curve.csv")
    elif not resume and (out / "model.zip").exists():
        raise FileExistsError(f"{out} already holds a model; pass --resume to continue it or choose another --out")
    out.mkdir(parents=True, exist_ok=True)

    env = make_train_env(cfg, seed, monitor_dir=out / "monitor")
    cls = algo_class(cfg.algo)
    model, resumed_from, skipped = None, None, []
    if resume:
        _remove_temporaries(out / "checkpoints")
        model, resumed_from = _load_checkpoint(cls, env, out, skipped)
        if model is None and checkpoints(out):
            _warn(f"no checkpoint in {out / 'checkpoints'} loads: training from scratch")
    if model is None:
        model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=verbose, **sb3_kwargs(cfg))
    model.set_logger(configure(str(out / "tb"), ["csv", "tensorboard"]))

    meta = {
        "config": cfg.to_dict(),
        "learner": algo,
        "seed": seed,
        "timesteps": timesteps,
        "git_revision": git_revision(),
        "versions": _versions(),
        "command": " ".join(sys.argv) if Path(sys.argv[0]).stem == "train" else None,
        "resumed_from": resumed_from,
        "skipped_checkpoints": skipped,
        "restarts": list(restarts or []),
        "finished": False,
    }
    prior_wall += sum(float(r["wall_time_s"]) for r in restarts or [])
    t0 = time.perf_counter()
    remaining = timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(
            remaining,
            callback=_callbacks(out, checkpoint_freq, cfg.n_envs, prior_wall) + list(extra_callbacks or []),
            progress_bar=progress_bar,
            reset_num_timesteps=resumed_from is None,
        )
    _save_atomic(model.save, out / "model.zip")
    if remaining > 0:
        save_checkpoint(model, out)  # the final state, for a later --resume to more steps
    env.close()
    meta.update(
        num_timesteps=int(model.num_timesteps),
        wall_time_s=prior_wall + time.perf_counter() - t0,
        finished=True,
    )
    tmp = meta_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(meta, indent=2))
    tmp.replace(meta_path)
    return meta


def finished_run(out: Path | str, timesteps: int) -> dict[str, Any] | None:
    """The config.json of a finished run in ``out`` of at least ``timesteps`` steps whose
    model.zip is there; None otherwise."""
    out = Path(out)
    meta = _read_meta(out / "config.json")
    if meta and meta.get("finished") and meta.get("num_timesteps", 0) >= timesteps and (out / "model.zip").exists():
        return meta
    return None


def _read_meta(path: Path) -> dict[str, Any] | None:
    """The config.json of an earlier run, or None when absent or unreadable (with a warning)."""
    if not path.exists():
        return None
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        _warn(f"ignoring {path}: it does not parse ({exc})")
        return None
    return meta if isinstance(meta, dict) else None


def read_learning_curve(path: Path) -> dict[str, np.ndarray]:
    """The columns (CURVE_COLUMNS) of a learning_curve.csv as float arrays, one entry per row (empty
    arrays for a curve without one)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in CURVE_COLUMNS}


def _curve_wall_time(path: Path) -> float:
    """Wall time (s) of the last row logged in a learning curve (an interrupted run's cost)."""
    if not path.exists():
        return 0.0
    wall = read_learning_curve(path)["wall_time_s"]
    return float(wall[-1]) if wall.size else 0.0


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    import cdra_gym

    return {
        "cdra_gym": cdra_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m agents.rl.train",
        description="Train a stable-baselines3 baseline on a CDRA env with its recipe in "
        "agents/rl/hyperparams/ALGO.yml (rl-zoo's format, keyed by env id).",
    )
    ap.add_argument(
        "--algo",
        required=True,
        choices=LEARNERS,
        help="the stable-baselines3 algorithm, or residual-sac (SAC's correction on top of a base controller)",
    )
    ap.add_argument(
        "--env",
        default="CDRA-Track-v0",
        help="env id to train on (default CDRA-Track-v0, random references; a paper task id is the second setting)",
    )
    ap.add_argument(
        "--timesteps", type=int, help="total env steps to train for (5 ms each; default: the recipe's n_timesteps)"
    )
    ap.add_argument("--seed", type=int, help="seed of the model and the training envs (default 0)")
    ap.add_argument("--out", type=Path, required=True, help="output directory (model.zip, config.json, logs)")
    ap.add_argument(
        "--resume",
        action="store_true",
        help="continue from the newest checkpoint in --out (one that does not load is skipped, with a warning)",
    )
    ap.add_argument(
        "--checkpoint-freq", type=int, default=25_000, help="save model and replay buffer every N steps (default 25000)"
    )
    ap.add_argument(
        "--hyperparams", type=Path, help="a recipe file in rl-zoo's format (default: agents/rl/hyperparams/ALGO.yml)"
    )
    ap.add_argument("--no-progress", action="store_true", help="hide SB3's progress bar (e.g. in log files)")
    args = ap.parse_args(argv)
    if args.timesteps is not None and args.timesteps < 1:
        ap.error(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.seed is not None and args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    if args.checkpoint_freq < 1:
        ap.error(f"--checkpoint-freq must be >= 1, got {args.checkpoint_freq}")
    if args.hyperparams is not None and not args.hyperparams.is_file():
        ap.error(f"--hyperparams {args.hyperparams}: no such file")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} is a file, not a directory")
    try:
        meta = train(
            args.algo,
            args.env,
            args.timesteps,
            args.seed,
            args.out,
            resume=args.resume,
            progress_bar=not args.no_progress,
            checkpoint_freq=args.checkpoint_freq,
            hyperparams=args.hyperparams,
        )
    except (ValueError, FileExistsError) as exc:
        ap.error(str(exc))
    print(
        f"trained {args.algo} on {args.env} (seed {meta['seed']}): {meta['num_timesteps']} steps in {meta['wall_time_s']:.0f} s -> {args.out}/model.zip"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
