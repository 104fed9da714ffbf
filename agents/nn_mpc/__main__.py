"""``python -m agents.nn_mpc --task {rhombus,circle,track} --out DIR``: one NN-MPC closed loop.

Writes DIR/metrics.json (mse in m^2 as the paper's Eq. 3 averaged over both coordinates, rmse_mm,
max_error_mm, step_ms_median, step_ms_p99, solver_failures, ...) and the paper's figures for it:
trajectory.png (Figs. 9, 12), error.png (Figs. 10, 13), pulleys.png (Figs. 11, 14).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents.nn_mpc.controller import BACKENDS, ONLINE_UPDATES, PRESETS, MPCConfig
from agents.nn_mpc.run import PLANTS, TASKS, RunSpec, run, write_outputs


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--param takes NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param {name}: {value!r} is not a number") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m agents.nn_mpc", description=__doc__.split("\n")[0])
    ap.add_argument("--task", choices=TASKS, required=True, help="reference to track (track: random, from --seed)")
    ap.add_argument("--surrogate", default=None, help="path of a saved surrogate (default: the shipped static one)")
    ap.add_argument(
        "--surrogate-kind", choices=("static", "dynamic"), default="static", help="kind of the shipped default to load"
    )
    ap.add_argument("--preset", choices=PRESETS, default="default", help="default: |u| <= pi; paper: Table 3's pi/3")
    ap.add_argument(
        "--plant", choices=PLANTS, default="physics", help="physics plant, or the surrogate itself (Fig. 8)"
    )
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--backend", choices=BACKENDS, default="daqp", help="QP path: hand-condensed DAQP or cvxpy DPP")
    ap.add_argument("--online-update", choices=ONLINE_UPDATES, default="none", help="online model update")
    ap.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="ArmParams override of the plant",
    )
    ap.add_argument("--seed", type=int, default=0, help="env seed (the random reference of --task track)")
    ap.add_argument("--steps", type=int, default=None, help="stop after this many steps (default: the whole task)")
    ap.add_argument("--action-mode", choices=("rate", "position"), default="rate", help="the env's action mode")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from agents.nn_mpc.controller import _load
    from cdra_gym.physics import ArmParams

    params = dict(args.param)
    try:
        plant_params = ArmParams().replace(**params)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.surrogate is not None or args.surrogate_kind != "static":
        from agents.surrogates import load_surrogate

        surrogate = load_surrogate(args.surrogate, kind=args.surrogate_kind, params=plant_params)
    else:
        surrogate = _load(None, plant_params)
    config = MPCConfig(preset=args.preset, backend=args.backend, online_update=args.online_update)
    spec = RunSpec(
        task=args.task,
        plant=args.plant,
        config=config,
        params=params,
        seed=args.seed,
        steps=args.steps,
        action_mode=args.action_mode,
    )
    metrics, ep = run(spec, surrogate=surrogate)
    metrics["surrogate_path"] = args.surrogate
    title = f"{args.task}, {args.plant} plant, {args.preset} preset"
    write_outputs(args.out, metrics, ep, title=title)
    keys = ("mse", "rmse_mm", "max_error_mm", "step_ms_median", "step_ms_p99", "solver_failures")
    print(json.dumps({k: metrics[k] for k in keys}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
