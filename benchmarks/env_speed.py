"""Single-env stepping speed of every CDRA id beside Reacher-v5 (MuJoCo), CartPole-v1, the bare
pymunk world the CDRA envs wrap and the previous plant (ArmSim before the elastic cables, read from
git), measured side by side in one run. Writes the timings and the machine they ran on to
docs/benchmarks.json and renders docs/benchmarks.md from it (``--render-only``: from the JSON alone).

    python -m benchmarks.env_speed [--steps 4000] [--repeats 5] [--baseline REV] [--out docs/benchmarks.md]
        [--render-only]
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.util
import json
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
from benchmarks import stored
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


def _bare_pymunk(steps: int) -> float:
    """The same pymunk space stepped as ArmSim does (substeps per control step), nothing else."""
    sim = ArmSim()
    space, dt, n = sim.space, sim.params.sim_dt, sim.params.pymunk_steps
    t0 = time.perf_counter()
    for _ in range(steps * n):
        space.step(dt)
    return steps / (time.perf_counter() - t0)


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
    u = sim.state().pulley_angles
    t0 = time.perf_counter()
    for m in moves:
        u = sim.step(u + m).pulley_angles
    return steps / (time.perf_counter() - t0)


def _profile(steps: int) -> list[dict]:
    """Where ArmSim.step's time goes: cProfile's own time per function over random actions (the
    profiler slows Python calls, so read the shares, not the totals), the eight largest."""
    sim = ArmSim()
    rng = np.random.default_rng(0)
    moves = rng.uniform(-1, 1, (steps, 3)) * sim.params.pulley_rate_limit
    u = sim.state().pulley_angles
    profiler = cProfile.Profile()
    profiler.enable()
    for m in moves:
        u = sim.step(u + m).pulley_angles
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    total = sum(v[2] for v in stats.values())
    rows = sorted(stats.items(), key=lambda kv: kv[1][2], reverse=True)[:8]
    return [
        {
            "function": f"{Path(path).name if path != '~' else 'built-in'}:{name}",
            "calls_per_step": ncalls / steps,
            "share": tottime / total,
        }
        for (path, _, name), (_, ncalls, tottime, *_rest) in rows
    ]


def measure(steps: int = 4000, repeats: int = 5, baseline: str = PREVIOUS_PLANT) -> dict:
    """Every entry timed ``repeats`` times, interleaved, with the machine's facts and the profile."""
    # name -> (what it is, the timing); "what" is the env id for an env, else arm_sim, previous, bare
    entries: dict[str, tuple[str, Callable[[], float]]] = {
        f"{i} (gym.make)": (i, lambda i=i: _time_env(i, steps)) for i in cdra_gym.ENV_IDS
    }
    entries["ArmSim.step (physics, no env)"] = ("arm_sim", lambda: _arm_sim(steps))
    previous = _previous_plant(baseline) if baseline else None
    if previous is not None:
        old = ArmParams(solver_iterations=300)
        entries[f"previous ArmSim.step ({baseline}, rigid cable contacts)"] = (
            "previous",
            lambda: _arm_sim(steps, lambda: previous(old)),
        )
    entries["bare pymunk space.step x substeps"] = ("bare", lambda: _bare_pymunk(steps))
    for other in ("Reacher-v5", "CartPole-v1"):
        try:
            gym.make(other).close()
        except Exception as exc:  # a missing optional dependency (mujoco) is reported, not fatal
            print(f"skipping {other}: {exc}")
            continue
        entries[f"{other} (gym.make)"] = (other, lambda other=other: _time_env(other, steps))

    from agents.rl.common import git_revision

    machine_before = stored.machine()
    samples: dict[str, list[float]] = {name: [] for name in entries}
    # interleave the entries so that machine load hits all of them alike
    for r in range(repeats):
        for name, (_, fn) in entries.items():
            samples[name].append(fn())
        print(f"repeat {r + 1}/{repeats} done", flush=True)
    return {
        "settings": {"steps": steps, "repeats": repeats, "baseline": baseline},
        "git_revision": git_revision(),
        "cdra_gym": cdra_gym.__version__,
        "machine": {**machine_before, "load_average_1min_after": stored.machine()["load_average_1min"]},
        "entries": [{"name": name, "what": what, "steps_per_s": samples[name]} for name, (what, _) in entries.items()],
        "profile": {"steps": steps, "rows": _profile(steps)},
    }


def render(data: dict) -> str:
    """docs/benchmarks.md from the stored timings (no measurement here)."""
    st, mc = data["settings"], data["machine"]
    samples = {e["what"]: e["steps_per_s"] for e in data["entries"]}
    med = {what: statistics.median(v) for what, v in samples.items()}
    options = "".join(
        f" --{k} {st[k]}"
        for k, default in (("steps", 4000), ("repeats", 5), ("baseline", PREVIOUS_PLANT))
        if st[k] != default
    )
    lines = [
        "# Benchmarks: environment speed",
        "",
        f"Generated by `python -m benchmarks.env_speed{options}` into `docs/benchmarks.json` (git "
        f"{data['git_revision'][:12]}, cdra-gym {data['cdra_gym']}), rendered from it; do not edit by hand.",
        f"Single env, random actions, median of {st['repeats']} interleaved timings of {st['steps']} steps each, "
        f"on {mc['processor']} (Python {mc['python']}, {mc['cpus']} CPUs; 1-minute load average "
        f"{mc['load_average_1min']:.2f} before the timings, {mc['load_average_1min_after']:.2f} after): absolute "
        "figures move with the machine's other load, ratios measured side by side are the ones to read.",
        "",
        "| what | steps/s (median) | min | max |",
        "|---|---:|---:|---:|",
    ]
    for e in data["entries"]:
        v = e["steps_per_s"]
        lines.append(f"| {e['name']} | {statistics.median(v):,.0f} | {min(v):,.0f} | {max(v):,.0f} |")
    rhombus, bare, arm = med["CDRA-Rhombus-v0"], med["bare"], med["arm_sim"]
    lines += ["", "## Targets", ""]
    if "Reacher-v5" in med:
        reacher = med["Reacher-v5"]
        verdict = "met" if rhombus >= reacher else "missed"
        lines.append(
            f"- CDRA-Rhombus-v0 at least as fast as Reacher-v5: {rhombus:,.0f} vs {reacher:,.0f} steps/s, "
            f"ratio {rhombus / reacher:.2f} ({verdict})."
        )
    ratio = bare / rhombus
    verdict = "met" if ratio <= 2 else "missed"
    lines.append(f"- The env costs at most 2x the bare pymunk stepping it wraps: {ratio:.2f}x ({verdict}).")
    lines.append(
        "- The env against the physics step it wraps (ArmSim.step: the cable solve, pymunk, the "
        f"post-stabilisation): {arm / rhombus:.2f}x."
    )
    if "previous" in med:
        old = med["previous"]
        floor = "met" if arm >= old else "missed"
        lines.append(
            f"- Floor: the plant is not slower than the previous one at the default parameters: ArmSim.step "
            f"{arm:,.0f} vs {old:,.0f} steps/s, ratio {arm / old:.2f} ({floor})."
        )
    # the three are timed in every repeat: the median of the differences within a repeat
    us = {what: [1e6 / v for v in e] for what, e in samples.items() if what in ("CDRA-Rhombus-v0", "arm_sim", "bare")}
    sim_us = statistics.median(a - b for a, b in zip(us["arm_sim"], us["bare"], strict=True))
    env_us = statistics.median(a - b for a, b in zip(us["CDRA-Rhombus-v0"], us["arm_sim"], strict=True))
    lines.append(
        f"- Of an env step, bare pymunk takes {1e6 / bare:.0f} us, ArmSim's cable solve, post-stabilisation and "
        f"read-out {sim_us:.0f} us, the env (observation, reward, info, wrappers) {env_us:.0f} us (medians over "
        "the repeats of the differences within a repeat)."
    )
    pr = data["profile"]
    lines += [
        "",
        "## Where ArmSim.step's time goes",
        "",
        f"cProfile over {pr['steps']} steps of random actions: each function's own time, as a share of the step.",
        "",
        "| function | calls per step | share of the time |",
        "|---|---:|---:|",
    ]
    for row in pr["rows"]:
        lines.append(f"| `{row['function']}` | {row['calls_per_step']:.1f} | {100 * row['share']:.0f}% |")
    return "\n".join(lines) + "\n"


def render_page(docs: Path) -> str:
    """docs/benchmarks.md from docs/benchmarks.json alone (for ``benchmarks.pages``)."""
    return render(json.loads((docs / "benchmarks.json").read_text()))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4000, help="steps per timing (default 4000)")
    parser.add_argument("--repeats", type=int, default=5, help="timings per entry; the median is reported (default 5)")
    parser.add_argument(
        "--baseline",
        default=PREVIOUS_PLANT,
        help=f"git revision of the previous plant timed beside today's (default {PREVIOUS_PLANT}; '' skips it)",
    )
    stored.add_arguments(parser, "docs/benchmarks.md")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")
    return stored.write(args.out, lambda: measure(args.steps, args.repeats, args.baseline), render, args.render_only)


if __name__ == "__main__":
    main()
