"""What the harder worlds of cdra_gym.envs.presets do, measured: the ringing of the links when the
pulleys stop, the ik-pi baseline with its safety figures, and env steps/s at the corners of the
randomised box. Writes docs/presets.json and docs/presets.md (rendered from the JSON; ``--steps N``:
a smoke run, the ik-pi episodes and the timed runs cut to N steps and at most N resets counted, as the
stored protocol and the page say).

    python -m benchmarks.presets [--out docs] [--render-only] [--steps N]
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import agents
import cdra_gym
from benchmarks import stored
from benchmarks.pages import replace_text
from benchmarks.reports.presets import render
from cdra_gym.envs.presets import WORLDS, env_id
from cdra_gym.evaluation import run_episode
from cdra_gym.physics import ArmParams
from cdra_gym.provenance import git_revision
from cdra_gym.tasks import PAPER_TASKS, TASKS

REPO = Path(__file__).resolve().parents[1]
MOVE_STEPS = 500  # ik-pi along the rhombus's first side for 2.5 s, at 89 mm/s ...
HOLD_STEPS = 600  # ... then the pulleys held for 3 s
RING_THRESHOLD = 5e-4  # m: an extremum of the end effector's swing counted as an oscillation half
RANDOMIZED_SEEDS = range(5)
SPEED_STEPS = 400
DRAWS = 500  # resets of CDRA-Track-Randomized-v0 whose pymunk steps are counted
# the first try at a soft cable, beside the preset chosen
RING_CASES = {
    "default": {},
    "issue (k=50, c=0.5)": {"cable_stiffness": 50.0, "cable_damping": 0.5},
    **{name: dict(w.params) for name, w in WORLDS.items() if not w.randomize},
}


def ringing(params: dict) -> dict:
    """ik-pi for MOVE_STEPS on CDRA-Rhombus-v0 with these params, then the pulleys held: the end
    effector's swing about where it comes to rest (the mean of its last 0.5 s)."""
    env = gym.make("CDRA-Rhombus-v0", params=params)
    base = env.unwrapped
    agent = agents.make("ik-pi")
    obs, info = env.reset(seed=0)
    agent.reset(env)
    for _ in range(MOVE_STEPS):
        obs, *_, info = env.step(agent.act(obs, info))
    ee, slack = [], 0
    for _ in range(HOLD_STEPS):
        obs, *_, info = env.step(base.action_for(info["pulley_angles"]))
        ee.append(info["ee_pos"])
        slack += bool(info["cable_slack"].any())
    dev = np.array(ee) - np.mean(ee[-100:], axis=0)
    x = dev @ np.linalg.svd(dev, full_matrices=False)[2][0]  # along the main direction of the swing
    extrema = [
        i for i in range(1, len(x) - 1) if (x[i] - x[i - 1]) * (x[i + 1] - x[i]) < 0 and abs(x[i]) > RING_THRESHOLD
    ]
    dt = base.params.control_dt
    p = base.params
    return {
        "params": params,
        "damping_ratio_link_a": p.cable_damping_ratio,
        "pymunk_steps": p.pymunk_steps,
        "peak_mm": float(np.abs(x).max() * 1e3),
        "oscillations": len(extrema) / 2,
        "last_extremum_s": float(extrema[-1] * dt) if extrema else 0.0,
        "after_1s_mm": float(np.abs(x[int(round(1 / dt)) :]).max() * 1e3),
        "time_slack_s": slack * dt,
    }


def ik_pi(world: str | None, steps: int | None = None) -> list[dict]:
    """ik-pi on the rhombus and the circle in ``world`` (None: the default), with the safety figures
    (``steps``: the first steps of each episode only)."""
    rows = []
    for task in (TASKS[name].title for name in PAPER_TASKS):
        seeds = RANDOMIZED_SEEDS if world and WORLDS[world].randomize else [0]
        for seed in seeds:
            env, agent = gym.make(env_id(task, world)), agents.make("ik-pi")
            m = run_episode(env, agent, seed=seed, max_steps=steps).metrics()
            keep = ("rmse_mm", "max_error_mm", "time_on_stop_s", "time_slack_s", "time_at_slip_s")
            rows.append({"world": world or "default", "task": task, "seed": seed, **{k: m[k] for k in keep}})
    return rows


def steps_per_s(params: dict, steps: int = SPEED_STEPS) -> float:
    env = gym.make("CDRA-Track-v0", params=params)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps / (time.perf_counter() - t0)


def speed(steps: int = SPEED_STEPS, draws: int = DRAWS) -> dict:
    """Steps/s (CDRA-Track-v0, random actions, one run of ``steps`` each) at the default params and at
    every corner of the Randomized box, and the pymunk steps of ``draws`` draws from the box."""
    box = WORLDS["Randomized"].randomize
    corners = []
    for corner in itertools.product(*((b[0], b[1]) for b in box.values())):
        params = dict(zip(box, corner, strict=True))
        corners.append(
            {
                "params": params,
                "pymunk_steps": ArmParams(**params).pymunk_steps,
                "steps_per_s": steps_per_s(params, steps),
            }
        )
    env = gym.make("CDRA-Track-Randomized-v0", duration=0.1).unwrapped
    drawn = []
    for seed in range(draws):
        env.reset(seed=seed)
        drawn.append(env.params.pymunk_steps)
    return {
        "default_steps_per_s": steps_per_s({}, steps),
        "corners": corners,
        "draws_pymunk_steps": {
            "mean": float(np.mean(drawn)),
            "median": float(np.median(drawn)),
            "p90": float(np.percentile(drawn, 90)),
            "max": int(np.max(drawn)),
        },
    }


def measure(steps: int | None = None) -> dict:
    """Every measurement of the page with its protocol; ``steps`` cuts the ik-pi episodes and the timed
    runs to that many steps and counts at most that many resets (a smoke run; the ringing runs keep
    their lengths, which its figures need)."""
    protocol = {
        "move_steps": MOVE_STEPS,
        "hold_steps": HOLD_STEPS,
        "ring_threshold_m": RING_THRESHOLD,
        "randomized_seeds": list(RANDOMIZED_SEEDS),
        "speed_steps": SPEED_STEPS if steps is None else min(SPEED_STEPS, steps),
        "draws": DRAWS if steps is None else min(DRAWS, steps),
    }
    if steps is not None:  # the whole 20 s episodes otherwise
        protocol["episode_steps"] = steps
    return {
        "git_revision": git_revision(REPO),
        "cdra_gym": cdra_gym.__version__,
        "protocol": protocol,
        "ringing": {name: ringing(p) for name, p in RING_CASES.items()},
        "ik_pi": [row for world in (None, *WORLDS) for row in ik_pi(world, steps)],
        "speed": speed(protocol["speed_steps"], protocol["draws"]),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=REPO / "docs", help="directory for presets.json and presets.md")
    parser.add_argument("--render-only", action="store_true", help="rebuild presets.md from presets.json")
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="cut the ik-pi episodes and the timed runs to this many steps, >= 1 (a smoke run; default: whole)",
    )
    args = parser.parse_args(argv)
    path = args.out / "presets.json"
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} exists and is not a directory")
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if args.render_only and not path.is_file():
        parser.error(f"--render-only: no {path} in --out {args.out} to render from")
    data = stored.load_or_measure(path, lambda: measure(args.steps), args.render_only)
    replace_text(args.out / "presets.md", render(data))


if __name__ == "__main__":
    main()
