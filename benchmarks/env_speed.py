"""Single-env stepping speed of every CDRA id beside Reacher-v5 (MuJoCo), CartPole-v1, the bare
pymunk world the CDRA envs wrap and the previous plant (ArmSim before the elastic cables, read from
git), measured side by side in one run; writes docs/benchmarks.md.

    python -m benchmarks.env_speed [--steps 4000] [--repeats 5] [--baseline REV] [--out docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.util
import platform
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import cdra_gym
from cdra_gym.physics import ArmParams, ArmSim


def _time_env(env_id: str, steps: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    elapsed = time.perf_counter() - t0
    env.close()
    return steps / elapsed


def _time_loop(step: Callable[[int], None], steps: int) -> float:
    t0 = time.perf_counter()
    for k in range(steps):
        step(k)
    return steps / (time.perf_counter() - t0)


def _bare_pymunk(steps: int) -> float:
    """The same pymunk space stepped as ArmSim does (substeps per control step), nothing else."""
    sim = ArmSim()
    space, dt, n = sim._space, sim.params.sim_dt, sim.params.pymunk_steps

    def step(_: int) -> None:
        for _ in range(n):
            space.step(dt)

    return _time_loop(step, steps)


PREVIOUS_PLANT = "e6ca74b"
"""The last revision whose ArmSim treated an engaged cable as a rigid contact (before the
spring-damper cables); its own default was 300 solver iterations."""


def _previous_plant(rev: str) -> type | None:
    """ArmSim as it was at ``rev`` (its sim.py from git, run against today's kinematics and
    parameters), or None where git or the revision is not there."""
    try:
        source = subprocess.run(
            ["git", "show", f"{rev}:cdra_gym/physics/sim.py"], capture_output=True, text=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"skipping the previous plant ({rev}): {exc}")
        return None
    path = Path(tempfile.mkdtemp()) / "previous_sim.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("previous_sim", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module.ArmSim


def _arm_sim(steps: int, make: Callable[[], object] = ArmSim) -> float:
    """ArmSim.step: the cable solve, pymunk, the post-stabilisation and the state read-out."""
    sim = make()
    rng = np.random.default_rng(0)
    moves = rng.uniform(-1, 1, (steps, 3)) * sim.params.pulley_rate_limit

    def step(k: int) -> None:
        sim.step(sim._pulley + moves[k])

    return _time_loop(step, steps)


def _profile(steps: int) -> list[str]:
    """Where ArmSim.step's time goes: cProfile's own time per function over random actions (the
    profiler slows Python calls, so read the shares, not the totals)."""
    sim = ArmSim()
    rng = np.random.default_rng(0)
    moves = rng.uniform(-1, 1, (steps, 3)) * sim.params.pulley_rate_limit
    profiler = cProfile.Profile()
    profiler.enable()
    for m in moves:
        sim.step(sim._pulley + m)
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    total = sum(v[2] for v in stats.values())
    rows = sorted(stats.items(), key=lambda kv: kv[1][2], reverse=True)[:8]
    out = [
        "## Where ArmSim.step's time goes",
        "",
        f"cProfile over {steps} steps of random actions: each function's own time, as a share of the step.",
        "",
        "| function | calls per step | share of the time |",
        "|---|---:|---:|",
    ]
    for (path, _, name), (_, ncalls, tottime, *_rest) in rows:
        where = Path(path).name if path != "~" else "built-in"
        out.append(f"| `{where}:{name}` | {ncalls / steps:.1f} | {100 * tottime / total:.0f}% |")
    return out


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4000, help="steps per timing (default 4000)")
    parser.add_argument("--repeats", type=int, default=5, help="timings per entry; the median is reported (default 5)")
    parser.add_argument(
        "--baseline",
        default=PREVIOUS_PLANT,
        help=f"git revision of the previous plant timed beside today's (default {PREVIOUS_PLANT}; '' skips it)",
    )
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks.md"), help="Markdown file to write")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")

    entries: dict[str, Callable[[], float]] = {
        f"{i} (gym.make)": (lambda i=i: _time_env(i, args.steps)) for i in cdra_gym.ENV_IDS
    }
    entries["ArmSim.step (physics, no env)"] = lambda: _arm_sim(args.steps)
    previous = _previous_plant(args.baseline) if args.baseline else None
    if previous is not None:
        old = ArmParams(solver_iterations=300)
        entries[f"previous ArmSim.step ({args.baseline}, rigid cable contacts)"] = lambda: _arm_sim(
            args.steps, lambda: previous(old)
        )
    entries["bare pymunk space.step x substeps"] = lambda: _bare_pymunk(args.steps)
    for other in ("Reacher-v5", "CartPole-v1"):
        try:
            gym.make(other).close()
        except Exception as exc:  # a missing optional dependency (mujoco) is reported, not fatal
            print(f"skipping {other}: {exc}")
            continue
        entries[f"{other} (gym.make)"] = lambda other=other: _time_env(other, args.steps)

    samples: dict[str, list[float]] = {name: [] for name in entries}
    # interleave the entries so that machine load hits all of them alike
    for r in range(args.repeats):
        for name, fn in entries.items():
            samples[name].append(fn())
        print(f"repeat {r + 1}/{args.repeats} done", flush=True)
    med = {name: statistics.median(v) for name, v in samples.items()}

    rhombus = med["CDRA-Rhombus-v0 (gym.make)"]
    bare = med["bare pymunk space.step x substeps"]
    reacher = med.get("Reacher-v5 (gym.make)")
    lines = [
        "# Benchmarks: environment speed",
        "",
        "Generated by `python -m benchmarks.env_speed"
        + (f" --steps {args.steps} --repeats {args.repeats}" if (args.steps, args.repeats) != (4000, 5) else "")
        + "`; do not edit by hand.",
        f"Single env, random actions, median of {args.repeats} interleaved timings of {args.steps} steps each, "
        f"on {platform.processor() or platform.machine()} ({platform.python_version()}), a shared 2-core machine: "
        "absolute figures are noisy, ratios measured side by side are the ones to read.",
        "",
        "| what | steps/s (median) | min | max |",
        "|---|---:|---:|---:|",
    ]
    for name, v in samples.items():
        lines.append(f"| {name} | {med[name]:,.0f} | {min(v):,.0f} | {max(v):,.0f} |")
    lines += ["", "## Targets", ""]
    if reacher:
        verdict = "met" if rhombus >= reacher else "missed"
        lines.append(
            f"- CDRA-Rhombus-v0 at least as fast as Reacher-v5: {rhombus:,.0f} vs {reacher:,.0f} steps/s, ratio {rhombus / reacher:.2f} ({verdict})."
        )
    ratio = bare / rhombus
    verdict = "met" if ratio <= 2 else "missed"
    lines.append(f"- The env costs at most 2x the bare pymunk stepping it wraps: {ratio:.2f}x ({verdict}).")
    sim_ratio = med["ArmSim.step (physics, no env)"] / rhombus
    lines.append(
        f"- The env against the physics step it wraps (ArmSim.step: the cable solve, pymunk, the post-stabilisation): {sim_ratio:.2f}x."
    )
    arm = med["ArmSim.step (physics, no env)"]
    old_name = f"previous ArmSim.step ({args.baseline}, rigid cable contacts)"
    if old_name in med:
        floor = "met" if arm >= med[old_name] else "missed"
        lines.append(
            f"- Floor: the plant is not slower than the previous one at the default parameters: ArmSim.step "
            f"{arm:,.0f} vs {med[old_name]:,.0f} steps/s, ratio {arm / med[old_name]:.2f} ({floor})."
        )
    lines.append(
        f"- Of an env step, bare pymunk takes {1e6 / bare:.0f} us, ArmSim's cable solve, post-stabilisation and "
        f"read-out {1e6 / arm - 1e6 / bare:.0f} us, the env (observation, reward, info, wrappers) "
        f"{1e6 / rhombus - 1e6 / arm:.0f} us."
    )
    lines += ["", *_profile(args.steps)]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return med


if __name__ == "__main__":
    main()
