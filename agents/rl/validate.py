"""Score trained RL runs on validation references: how the RL track's recipes are compared.

    python -m agents.rl.validate --algo sac RUN [RUN ...] --amplitude 1.0 1.2 --out runs/validation.jsonl
    python -m agents.rl.validate --algo sac RUN [RUN ...] --family shapes --out runs/validation.jsonl

Each run (a training directory of ``agents.rl.train``, or a model zip) acts deterministically on
``--episodes`` random references of ``--env`` (CDRA-Track-v0), each ``--duration`` s long at each
``--amplitude`` (``cdra_gym.envs.references.random_reference``: 1.0 spans the joint range; 1.2
dwells on the joint stops a fifth of the time, as the paper's rhombus reaches them), or with
``--family shapes`` on random polygons and ellipses of the paper's kind from the paper's start
point (``random_shape``: the rhombus and circle are of this family, never among its draws), the
reference i drawn and run from env seed ``VALIDATION_SEED + i``. These
seeds are neither the training envs' (arm i of a training seeded s resets from s + i, and later
from its own generator) nor the leaderboard's held-out references (1001-1010), and they are never
the paper tasks, which stay the test set.

A row per (run, family, amplitude) is appended to ``--out`` (JSON lines) as it finishes: the pooled MSE
(m^2), the RMS error (mm), each episode's MSE and the seconds spent with a cable at its slip force
or a joint on its stop. A row already in ``--out`` for the same run, family, amplitude,
episodes and duration is not measured again, so an interrupted validation continues where it stopped. Each row
also carries what the run was trained with (seed, env id, env arguments, steps, hyperparameters and
the git revision it trained at), so rows of several recipes can be told apart and paired with the
leaderboard's runs of the same training. The table printed at the end has every row of the runs given.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from agents.argtypes import positive_float
from agents.rl.common import ALGOS
from cdra_gym.envs.tracking import FAMILIES as TRACK_FAMILIES

VALIDATION_SEED = 2001
"""Env seed of the first validation reference (reference i meets VALIDATION_SEED + i)."""
DEFAULT_EPISODES = 8
DEFAULT_DURATION = 20.0


FAMILIES = tuple(f for f in TRACK_FAMILIES if f != "mixed")
"""Validation reference families (TrackEnv's, but the mix): ``random_reference`` curves at each
``--amplitude``, or ``random_shape``'s polygons and ellipses of the paper's kind (the paper's own
never among them)."""


def row_key(row: dict[str, Any]) -> tuple[str, str, float | None, int, float, str]:
    """What makes two rows the same measurement (rows without a family are of random references)."""
    amplitude = row.get("amplitude")
    return (
        str(row["run"]),
        str(row.get("family", "random")),
        None if amplitude is None else float(amplitude),
        int(row["episodes"]),
        float(row["duration"]),
        str(row["env_id"]),
    )


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a validation file (none for a missing file); ValueError naming a line that is not JSON."""
    if not path.exists():
        return []
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n} is not a JSON row ({exc.msg})") from None
    return rows


def validate_run(
    algo: str,
    run: Path,
    amplitude: float | None,
    *,
    env_id: str,
    episodes: int,
    duration: float,
    family: str = "random",
) -> dict[str, Any]:
    """One row: ``run``'s policy on the validation references of ``family`` (random references of
    ``amplitude``, or random shapes, for which ``amplitude`` is None)."""
    from agents.rl.policy import SB3Agent
    from cdra_gym.evaluation import evaluate

    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    if (amplitude is None) != (family == "shapes"):
        raise ValueError(f"random references need an amplitude and shapes none, got {family!r} with {amplitude!r}")
    agent = SB3Agent(algo, run)
    # the env draws reference i from seed VALIDATION_SEED + i (TrackEnv's family argument)
    env_kwargs = {**agent.action_kwargs, "duration": duration, "family": family}
    if amplitude is not None:
        env_kwargs["amplitude"] = amplitude
    m = evaluate(agent, env_id, seed=VALIDATION_SEED, episodes=episodes, env_kwargs=env_kwargs)
    per = m["per_episode"] or [m]
    return {
        "run": str(run),
        "algo": algo,
        "env_id": env_id,
        "family": family,
        "amplitude": amplitude,
        "episodes": episodes,
        "duration": duration,
        "seed": VALIDATION_SEED,
        "mse": m["mse"],
        "rmse_mm": m["rmse_mm"],
        "per_episode_mse": [e["mse"] for e in per],
        "time_at_slip_s": m["time_at_slip_s"],
        "time_on_stop_s": m["time_on_stop_s"],
        "training_steps": agent.training_steps,
        "training_seed": agent.meta.get("seed"),
        "training_env_id": agent.cfg.env_id,
        "training_env_kwargs": agent.cfg.env_kwargs,
        "training_hyperparams": agent.cfg.hyperparams,
        "training_git_revision": agent.meta.get("git_revision"),
    }


def _amplitude_text(row: dict[str, Any]) -> str:
    """A row's amplitude as printed: the number, or ``shapes`` for the shapes family."""
    return "shapes" if row.get("amplitude") is None else f"{row['amplitude']:g}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m agents.rl.validate",
        description="Score trained RL runs on validation references (random references of seeds from "
        f"{VALIDATION_SEED}, never the training draws, the leaderboard's held-out references or the paper tasks).",
    )
    ap.add_argument("--algo", required=True, choices=ALGOS, help="the algorithm the runs were trained with")
    ap.add_argument("runs", nargs="+", type=Path, help="training directories of agents.rl.train, or model zips")
    ap.add_argument(
        "--amplitude",
        nargs="+",
        type=positive_float,
        default=[1.0],
        help="reference amplitudes, as a fraction of the joint limit (default 1.0; 1.2 dwells on the stops)",
    )
    ap.add_argument(
        "--family",
        choices=FAMILIES,
        default="random",
        help="random: random references at each --amplitude (default); shapes: random polygons and ellipses "
        "of the paper's kind from its start point (cdra_gym.envs.references.random_shape), --amplitude unused",
    )
    ap.add_argument("--env", default="CDRA-Track-v0", help="the random-reference env id (default CDRA-Track-v0)")
    ap.add_argument(
        "--episodes",
        type=int,
        default=DEFAULT_EPISODES,
        help=f"references per amplitude (default {DEFAULT_EPISODES})",
    )
    ap.add_argument(
        "--duration",
        type=positive_float,
        default=DEFAULT_DURATION,
        help=f"length of each reference in s (default {DEFAULT_DURATION:g})",
    )
    ap.add_argument("--out", type=Path, required=True, help="JSON-lines file the rows are appended to")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.out.is_dir():
        ap.error(f"--out {args.out} is a directory, not a file")
    for run in args.runs:
        if not run.exists():
            ap.error(f"{run}: no such training directory or model")
    try:
        done = {row_key(r): r for r in read_rows(args.out)}
    except ValueError as exc:
        ap.error(str(exc))
    from rich.progress import Progress

    amplitudes = [None] if args.family == "shapes" else args.amplitude
    todo = [(run, a) for run in args.runs for a in amplitudes]
    rows = []
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with Progress(transient=True) as progress:
        task = progress.add_task("validating", total=len(todo))
        for run, amplitude in todo:
            key = row_key(
                {"run": run, "family": args.family, "amplitude": amplitude, "episodes": args.episodes,
                 "duration": args.duration, "env_id": args.env}
            )  # fmt: skip
            if key not in done:
                try:
                    row = validate_run(
                        args.algo,
                        run,
                        amplitude,
                        env_id=args.env,
                        episodes=args.episodes,
                        duration=args.duration,
                        family=args.family,
                    )
                except (FileNotFoundError, ValueError) as exc:
                    ap.error(f"{run}: {exc}")
                with args.out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                done[key] = row
            rows.append(done[key])
            progress.advance(task)
    print(f"{'run':<48} {'amplitude':>9} {'MSE (m^2)':>10} {'RMS (mm)':>9} {'slip (s)':>9} {'on stop (s)':>11}")
    for r in rows:
        print(
            f"{r['run'][-48:]:<48} {_amplitude_text(r):>9} {r['mse']:>10.3g} {r['rmse_mm']:>9.1f} "
            f"{r['time_at_slip_s']:>9.2f} {r['time_on_stop_s']:>11.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
