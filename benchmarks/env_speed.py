"""Environment speed: every CDRA id through ``gym.make`` beside Reacher-v5 (MuJoCo) and CartPole-v1,
the previous revision's envs (the plant before it was compiled, from a git worktree), the slowest
corner of the Randomized world's box, the batched env (``gym.make_vec(..., "vector_entry_point")``)
at N = 1 to 1024 arms against Reacher-v5's single steps/s (and envpool's batched Reacher-v5 where it
installs), where one step's time goes, pymunk's own step (the floor) and the first run's compile
cost, measured side by side in one run. Writes docs/benchmarks.json and renders docs/benchmarks.md
from it (``--render-only``: from the JSON alone).

    python -m benchmarks.env_speed [--steps 4000] [--repeats 5] [--baseline REV] [--batch-steps 20000]
        [--out docs/benchmarks.md] [--render-only]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import cdra_gym
from benchmarks import stored
from benchmarks.pages import REPO, page_path_problem
from benchmarks.reports.env_speed import render
from cdra_gym.envs import _kernels
from cdra_gym.envs.presets import WORLDS
from cdra_gym.physics import ArmSim, kernels
from cdra_gym.physics.sim import FUNCTIONS
from cdra_gym.provenance import git_revision

BATCH_SIZES = (1, 16, 64, 256, 1024)
CLOCK = time.process_time
"""The clock of every step timing: the process's CPU time, which the machine's other load does not
stretch (the timed code runs on one thread); the first-run cost is wall time, as a user waits it."""


def _time_env(env_id: str, steps: int, **kwargs) -> float:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    t0 = CLOCK()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    elapsed = CLOCK() - t0
    env.close()
    return steps / elapsed


def _time_batch(env_id: str, n: int, arm_steps: int) -> float:
    """Arm-steps/s of the native vector env with n arms (random actions, autoreset on)."""
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    steps = max(20, arm_steps // n)
    actions = rng.uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    t0 = CLOCK()
    for a in actions:
        envs.step(a)
    elapsed = CLOCK() - t0
    envs.close()
    return n * steps / elapsed


def _time_envpool(n: int, arm_steps: int) -> float | None:
    """envpool's batched Reacher-v5 (or v4) with n envs, where envpool installs here."""
    try:
        import envpool
    except ImportError:
        return None
    for task in ("Reacher-v5", "Reacher-v4"):
        try:
            env = envpool.make_gymnasium(task, num_envs=n, batch_size=n, num_threads=1)
            break
        except Exception:  # noqa: BLE001 -- a task envpool does not register
            env = None
    if env is None:
        return None
    env.reset()
    steps = max(20, arm_steps // n)
    act = np.zeros((n, *env.action_space.shape), dtype=np.float32)
    t0 = CLOCK()
    for _ in range(steps):
        env.step(act)
    return n * steps / (CLOCK() - t0)


def _randomized_corners() -> list[dict]:
    box = WORLDS["Randomized"].randomize
    return [
        {k: (v, v) for k, v in zip(box, corner, strict=True)}
        for corner in itertools.product(*((b[0], b[1]) for b in box.values()))
    ]


CORNER_SCANS = 2
"""How many times each corner is timed by the scan that picks the slowest one."""


def _slowest_corner(steps: int) -> tuple[dict, dict[str, float]]:
    """The corner of the Randomized box whose env steps slowest, and each corner's steps/s: every
    corner timed ``CORNER_SCANS`` times over ``steps`` steps, each judged by its fastest timing (the
    one the machine's load hit least)."""
    scan: dict[str, float] = {}
    for pin in _randomized_corners():
        best = max(_time_env(CORNER_ENV, steps, randomize=pin) for _ in range(CORNER_SCANS))
        scan[json.dumps({k: v[0] for k, v in pin.items()})] = best
    slowest = min(scan, key=scan.__getitem__)
    return json.loads(slowest), scan


CORNER_ENV = "CDRA-Rhombus-Randomized-v0"


PREVIOUS = "86ddbde"
"""The last revision whose plant and env stepped in Python (before the compiled kernels)."""

_PREVIOUS_SCRIPT = """
import json, sys, time, gymnasium as gym, cdra_gym
steps = int(sys.argv[1]); out = {}
for env_id in sys.argv[2:]:
    env = gym.make(env_id); env.reset(seed=0); env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(steps)]
    t0 = time.process_time()
    for a in acts:
        _, _, te, tr, _ = env.step(a)
        if te or tr: env.reset()
    out[env_id] = steps / (time.process_time() - t0)
print(json.dumps(out))
"""


class _Previous:
    """The previous revision's envs, timed in a subprocess from a git worktree of it."""

    def __init__(self, rev: str) -> None:
        self.rev = rev
        self.dir = Path(tempfile.mkdtemp()) / "previous"
        subprocess.run(["git", "worktree", "add", "--detach", str(self.dir), rev], check=True, capture_output=True)

    def time(self, steps: int, ids: list[str]) -> dict[str, float]:
        env = {**os.environ, "PYTHONPATH": str(self.dir)}
        res = subprocess.run(
            [sys.executable, "-c", _PREVIOUS_SCRIPT, str(steps), *ids],
            cwd=self.dir,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        return json.loads(res.stdout.strip().splitlines()[-1])

    def close(self) -> None:
        subprocess.run(["git", "worktree", "remove", "--force", str(self.dir)], capture_output=True)


def _unknown_revision(rev: str) -> str | None:
    """Why ``rev`` names no commit of this repository (git's own words), or None."""
    res = subprocess.run(
        ["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"], cwd=REPO, capture_output=True, text=True
    )
    return None if res.returncode == 0 else f"not a commit of {REPO} {res.stderr.strip()}".rstrip()


SPLIT_ROUNDS = 3
"""Rounds of the step's split, each layer timed once per round; the least of its timings is kept
(one round leaves a layer at the mercy of a moment's load: a layer measured above the one that
includes it)."""


def _split(steps: int) -> dict[str, float]:
    """Where one CDRA-Rhombus-v0 step's time goes, in us per step: the whole step through
    ``gym.make``, the env's own step, the compiled task step (action map, plant, observation,
    reward, info row), the compiled plant step, and pymunk's own steps (the floor)."""
    env = gym.make("CDRA-Rhombus-v0")
    env.reset(seed=0)
    u = env.unwrapped
    a = np.zeros(3, dtype=np.float32)
    ptrs, consts, states = u._plant_rows
    one = np.ones(1, dtype=np.bool_)
    task_args = (ptrs, consts, states, u._tf, u._ti, u._refs, u._high, u._preview_offsets, a[None].astype(float), one)
    outs = (u._obs, u._rew, u._info, u._trunc, u._groups, u._scratch)
    targets = states[:, kernels.S_PULLEY : kernels.S_PULLEY + 3].copy()
    sim = ArmSim()
    space, h, n = sim.space, sim.params.sim_dt, sim.params.pymunk_steps

    def rewind() -> None:
        u._ti[0, _kernels.I_T] = 1

    def timed(fn: Callable[[], object]) -> float:
        t0 = CLOCK()
        for _ in range(steps):
            fn()
        return (CLOCK() - t0) / steps * 1e6

    layers = {
        "gym.make step": lambda: (env.step(a), rewind()),
        "env.unwrapped.step": lambda: (u.step(a), rewind()),
        "compiled task step": lambda: (_kernels.env_step(FUNCTIONS, *task_args, *outs), rewind()),
        "compiled plant step": lambda: kernels.step_arms(FUNCTIONS, ptrs, consts, states, targets, one),
        "pymunk's own steps (x pymunk_steps)": lambda: [space.step(h) for _ in range(n)],
    }
    rounds = [{name: timed(fn) for name, fn in layers.items()} for _ in range(SPLIT_ROUNDS)]
    return {name: min(r[name] for r in rounds) for name in layers}


def _compile_cost() -> dict[str, float]:
    """Seconds from a fresh interpreter to the first step of CDRA-Rhombus-v0 and of its vector env,
    with an empty numba cache (the first run on a machine) and with the cache it left."""
    script = (
        "import time; t=time.perf_counter(); import numpy as np, gymnasium as gym, cdra_gym; "
        "e=gym.make('CDRA-Rhombus-v0'); e.reset(seed=0); e.step(np.zeros(3, np.float32)); "
        "v=gym.make_vec('CDRA-Rhombus-v0', 2, vectorization_mode='vector_entry_point'); v.reset(seed=0); "
        "v.step(np.zeros((2, 3), np.float32)); print(time.perf_counter()-t)"
    )
    cache = tempfile.mkdtemp()
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = {}
    for label in ("first run (empty cache)", "later runs (cached)"):
        res = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
        out[label] = float(res.stdout.strip().splitlines()[-1])
    return out


def measure(steps: int = 4000, repeats: int = 5, baseline: str = PREVIOUS, batch_steps: int = 20000) -> dict:
    """Every entry timed ``repeats`` times, interleaved, with the machine's facts."""
    singles: dict[str, Callable[[], float]] = {i: (lambda i=i: _time_env(i, steps)) for i in cdra_gym.ENV_IDS}
    for other in ("Reacher-v5", "CartPole-v1"):
        try:
            gym.make(other).close()
        except Exception as exc:  # a missing optional dependency (mujoco) is reported, not fatal
            print(f"skipping {other}: {exc}")
            continue
        singles[other] = lambda other=other: _time_env(other, steps)
    previous = _Previous(baseline) if baseline else None
    world_ids = [cdra_gym.ENV_IDS[0], *(f"CDRA-Rhombus-{w}-v0" for w in WORLDS)]
    samples: dict[str, list[float]] = {name: [] for name in singles}
    prev: dict[str, list[float]] = {i: [] for i in world_ids} if previous else {}
    batch: dict[str, list[float]] = {str(n): [] for n in BATCH_SIZES}
    pool: dict[str, list[float]] = {str(n): [] for n in BATCH_SIZES}
    corner_speeds: list[float] = []
    machine_before = stored.machine()
    corner_pin, corner_scan = _slowest_corner(max(200, steps // 10))
    corner_box = {k: (v, v) for k, v in corner_pin.items()}
    try:
        for r in range(repeats):  # interleaved, so that the machine's load hits every entry alike
            for name, fn in singles.items():
                samples[name].append(fn())
            if previous:
                for k, v in previous.time(max(200, steps // 4), world_ids).items():
                    prev[k].append(v)
            for n in BATCH_SIZES:
                batch[str(n)].append(_time_batch("CDRA-Rhombus-v0", n, batch_steps))
                p = _time_envpool(n, batch_steps)
                if p is not None:
                    pool[str(n)].append(p)
            corner_speeds.append(_time_env(CORNER_ENV, steps, randomize=corner_box))
            print(f"repeat {r + 1}/{repeats} done", flush=True)
    finally:
        if previous:
            previous.close()
    return {
        "settings": {
            "steps": steps,
            "repeats": repeats,
            "baseline": baseline,
            "batch_steps": batch_steps,
            "clock": CLOCK.__name__,
        },
        "git_revision": git_revision(),
        "cdra_gym": cdra_gym.__version__,
        "machine": {**machine_before, "load_average_1min_after": stored.machine()["load_average_1min"]},
        "single": samples,
        "previous": prev,
        "randomized_slowest_corner": {
            "params": corner_pin,
            "steps_per_s": corner_speeds,
            "scan_steps": max(200, steps // 10),
            "scan_steps_per_s": corner_scan,
        },
        "batch": batch,
        "envpool": {k: v for k, v in pool.items() if v},
        "split_us": _split(steps),
        "compile_s": _compile_cost(),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4000, help="steps per single-env timing (default 4000)")
    parser.add_argument("--repeats", type=int, default=5, help="timings per entry; the median is reported (default 5)")
    parser.add_argument(
        "--baseline",
        default=PREVIOUS,
        help=f"git revision whose envs are timed beside today's, from a worktree (default {PREVIOUS}; '' skips it)",
    )
    parser.add_argument(
        "--batch-steps", type=int, default=20000, help="arm-steps per batched timing, at least 20 steps (default 20000)"
    )
    stored.add_arguments(parser, "docs/benchmarks.md")
    args = parser.parse_args(argv)
    for flag in ("steps", "repeats", "batch_steps"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')} must be >= 1, got {getattr(args, flag)}")
    if (why := page_path_problem(args.out)) is not None:
        parser.error(f"--out {why}")
    if args.render_only and not args.out.with_suffix(".json").is_file():
        parser.error(f"--render-only: no {args.out.with_suffix('.json')} beside --out {args.out} to render from")
    if args.baseline and not args.render_only and (why := _unknown_revision(args.baseline)) is not None:
        parser.error(f"--baseline {args.baseline!r}: {why}")
    return stored.write(
        args.out, lambda: measure(args.steps, args.repeats, args.baseline, args.batch_steps), render, args.render_only
    )


if __name__ == "__main__":
    main()
