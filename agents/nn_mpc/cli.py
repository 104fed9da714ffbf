"""``python -m agents.nn_mpc --task {rhombus,circle,track} --out DIR``: one NN-MPC closed loop.

Writes DIR/metrics.json (mse in m^2 as the paper's Eq. 3 averaged over both coordinates, rmse_mm,
max_error_mm, step_ms_median, step_ms_p99, solver_failures, ...) and the paper's figures for it:
trajectory.png (Figs. 9, 12), error.png (Figs. 10, 13), pulleys.png (Figs. 11, 14).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from agents.argtypes import int_at_least
from agents.nn_mpc.controller import BACKENDS, ONLINE_UPDATES, PRESETS, MPCConfig
from agents.nn_mpc.run import PLANTS, RunSpec, run, write_outputs
from cdra_gym.tasks import TASKS


def _param(text: str) -> tuple[str, int | float]:
    """NAME=VALUE; VALUE an integer literal (substeps=3) is an int, any other number a float."""
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--param takes NAME=VALUE, got {text!r}")
    for kind in (int, float):
        try:
            return name.strip(), kind(value)
        except ValueError:
            continue
    raise argparse.ArgumentTypeError(f"--param {name}: {value!r} is not a number")


_positive_int = int_at_least(1)
_natural = int_at_least(0)


def _surrogate_files(path: str) -> str | None:
    """Why the surrogate ``path`` (``.pt``, ``.json`` or neither) cannot be loaded for lack of a file
    (its weights named first, the file the user typed), or None."""
    stem = Path(path)
    if stem.suffix in (".pt", ".json"):
        stem = stem.with_suffix("")
    for f, what in ((stem.with_suffix(".pt"), "weights"), (stem.with_suffix(".json"), "metadata")):
        if not f.is_file():
            return f"--surrogate {path}: {f} does not exist (the model's {what})"
    return None


def _check_out(out: Path) -> str | None:
    """Why ``out`` cannot take the outputs (it is a file, or cannot be written), or None."""
    if out.exists() and not out.is_dir():
        return f"--out {out} exists and is not a directory"
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        return f"--out {out} cannot be written: {exc.strerror or exc}"
    return None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m agents.nn_mpc", description=__doc__.split("\n")[0])
    ap.add_argument("--task", choices=TASKS, required=True, help="reference to track (track: random, from --seed)")
    ap.add_argument("--surrogate", default=None, help="path of a saved surrogate (default: the shipped static one)")
    ap.add_argument(
        "--surrogate-kind",
        choices=("static", "dynamic"),
        default=None,
        help="kind of the shipped default to load (default static; a --surrogate file states its own kind)",
    )
    ap.add_argument("--preset", choices=PRESETS, default="default", help="default: |u| <= pi; paper: Table 3's pi/3")
    ap.add_argument(
        "--plant", choices=PLANTS, default="physics", help="physics plant, or the surrogate itself (Fig. 8)"
    )
    ap.add_argument("--out", type=Path, required=True, help="output directory (checked before the run)")
    ap.add_argument("--backend", choices=BACKENDS, default="daqp", help="QP path: hand-condensed DAQP or cvxpy DPP")
    ap.add_argument("--online-update", choices=ONLINE_UPDATES, default="none", help="online model update")
    ap.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="ArmParams override of the plant, repeatable (e.g. --param payload_mass=0.2 --param substeps=4)",
    )
    ap.add_argument("--seed", type=_natural, default=0, help="env seed, >= 0 (the random reference of --task track)")
    ap.add_argument(
        "--steps", type=_positive_int, default=None, help="stop after this many steps, >= 1 (default: the whole task)"
    )
    ap.add_argument("--action-mode", choices=("rate", "position"), default="rate", help="the env's action mode")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    from agents.surrogates import load_surrogate
    from cdra_gym.physics import ArmParams

    params = dict(args.param)
    try:
        plant_params = ArmParams().replace(**params)
        plant_params.pymunk_steps  # noqa: B018 -- a cable the plant cannot step is refused when this is read
    except ValueError as exc:
        ap.error(f"--param: {exc}")
    if args.surrogate is not None and (why := _surrogate_files(args.surrogate)) is not None:
        ap.error(why)
    kind = args.surrogate_kind or (None if args.surrogate else "static")
    try:
        surrogate = load_surrogate(args.surrogate, kind=kind, params=plant_params)
    except (FileNotFoundError, ValueError) as exc:
        ap.error(f"--surrogate {args.surrogate}: {exc}" if args.surrogate else str(exc))
    if surrogate.kind not in ("static", "dynamic"):
        ap.error(
            f"--surrogate {args.surrogate} is a {surrogate.kind!r} model: this command runs NNMPCAgent, on static "
            "and dynamic surrogates; the deadband one runs in agents.nn_mpc.DeadbandMPCAgent "
            "(agents.make('nn-mpc') in the horizontal world, python -m benchmarks.mpc_report --only-horizontal)"
        )
    if (why := _check_out(args.out)) is not None:  # last: it creates the directory
        ap.error(why)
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
