"""``python -m agents.sysid --out DIR``: chirp data, the paper's three static experiments, LM against
Adam, the dynamic surrogate and the open-loop replays; writes DIR/metrics.json, DIR/report.md,
DIR/figures/*.png, DIR/dataset.npz and DIR/models/{static,dynamic}.{pt,json}."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import shlex
import sys
import time
import timeit
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch
from tqdm.auto import tqdm

from agents.surrogates import save_surrogate
from agents.sysid import data as sysid_data
from agents.sysid.chain import chain_free_run, fit_chain
from agents.sysid.deadband import deadband_metrics, fit_deadband, free_run, horizon_metrics, state_records
from agents.sysid.dynamic import fit_dynamic, free_run_metrics, one_step_metrics, static_on_records
from agents.sysid.metrics import DEFAULT_HORIZON, fit_metrics
from agents.sysid.predictability import horizon_curve, plant_sensitivity
from agents.sysid.replay import REFERENCES, replay
from agents.sysid.report import figures, markdown, page_text, predictability_figure, world_section
from agents.sysid.static import divide_random, fit_static
from cdra_gym import jsonio
from cdra_gym.physics import ArmParams, forward_kinematics

EXPERIMENTS = ((10, (0.70, 0.15, 0.15)), (20, (0.80, 0.10, 0.10)), (20, (0.70, 0.15, 0.15)))
"""The paper's three experiments (section 2.3): hidden neurons and train/validation/test ratios."""


def experiment_name(hidden: int, ratios: tuple[float, float, float]) -> str:
    return f"static-h{hidden}-" + "/".join(str(round(r * 100)) for r in ratios)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    d = sysid_data.ChirpConfig()
    ap = argparse.ArgumentParser(
        prog="python -m agents.sysid",
        description=__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--out", type=Path, default=None, help="output directory (created); required unless --render-only")
    ap.add_argument("--seed", type=int, default=0, help="seed of the data, the splits and the weights")
    g = ap.add_argument_group("data (chirp excitation)")
    g.add_argument("--records", type=int, default=d.n_records, help="number of chirp records, each from rest")
    g.add_argument("--duration", type=float, default=d.record_duration, help="length of each record, s")
    g.add_argument(
        "--heldout", type=int, default=2, help="records held out of all fitting (dynamic test, static check)"
    )
    g.add_argument(
        "--mode",
        choices=("joint", "pulley"),
        default=d.mode,
        help="chirps per joint (default) or per pulley (the paper's literal setting)",
    )
    g.add_argument(
        "--amplitude",
        type=float,
        nargs=2,
        default=(d.amplitude_min, d.amplitude_max),
        metavar=("MIN", "MAX"),
        help="chirp amplitude range, fraction of joint_limit (joint mode) or of pi/2 (pulley mode)",
    )
    g.add_argument(
        "--f-start",
        type=float,
        nargs=2,
        default=(d.f_start_min, d.f_start_max),
        metavar=("MIN", "MAX"),
        help="range of the band's slow edge, Hz",
    )
    g.add_argument(
        "--f-end",
        type=float,
        nargs=2,
        default=(d.f_end_min, d.f_end_max),
        metavar=("MIN", "MAX"),
        help="range of the band's fast edge, Hz",
    )
    g.add_argument(
        "--hold",
        choices=sysid_data.HOLDS,
        default=d.hold,
        help="joint mode: which deadband edge each pulley holds its link on (ChirpConfig.hold; "
        "'auto': 'load' under gravity, 'acceleration' without it)",
    )
    g.add_argument(
        "--flip-time",
        type=float,
        default=d.flip_time,
        help="'acceleration' hold: time a pulley takes to cross its deadband (S-curve), s",
    )
    g.add_argument(
        "--params",
        type=str,
        default=None,
        help="the world: ArmParams overrides as a JSON object, e.g. '{\"gravity\": 0}' (default: the paper's)",
    )
    g.add_argument(
        "--world",
        type=str,
        default=None,
        help="name of the world in file names and the page: models <kind>-WORLD.pt, DOCS/sysid/WORLD/ "
        "(default: 'paper' for the paper's ArmParams, which keeps the plain names, else 'custom')",
    )
    g = ap.add_argument_group("static nets (Levenberg-Marquardt)")
    g.add_argument(
        "--max-epochs",
        type=int,
        default=400,
        help="LM epoch limit (trainlm's default is 1000; lowered to keep the whole run near 2 minutes)",
    )
    g.add_argument("--adam-epochs", type=int, default=3000, help="Adam epoch limit in the LM-vs-Adam comparison")
    g.add_argument("--adam-time", type=float, default=10.0, help="Adam time limit, s")
    g = ap.add_argument_group("dynamic net")
    g.add_argument("--na", type=int, default=2, help="output (residual) history length")
    g.add_argument("--nb", type=int, default=3, help="input history length (>= na + 1)")
    g.add_argument("--dyn-hidden", type=int, default=16, help="hidden neurons of the residual net")
    g.add_argument("--dyn-iters", type=int, default=200, help="Adam iterations of free-run training")
    g.add_argument(
        "--window", type=int, default=60, help="free-run training window, steps (Table 3's prediction horizon)"
    )
    g = ap.add_argument_group("deadband state-space model (agents.surrogates.DeadbandSurrogate)")
    g.add_argument("--db-hidden", type=int, default=16, help="hidden neurons of its free-link net")
    g.add_argument("--db-iters", type=int, default=300, help="Adam iterations of free-run training (0 skips it)")
    g.add_argument("--db-window", type=int, default=200, help="free-run training window, steps")
    g = ap.add_argument_group("outputs")
    g.add_argument(
        "--replay-steps",
        type=int,
        default=None,
        help="replay only the first N steps of each reference (0: skip the replays)",
    )
    g.add_argument(
        "--diagnostics",
        type=int,
        default=2,
        help="records per diagnostic dataset (pulley-mode and fast-band excitation); 0 skips them",
    )
    g.add_argument(
        "--models-dir",
        type=Path,
        default=None,
        help="where to save the surrogates (default OUT/models; agents/surrogates/models updates the shipped ones)",
    )
    g.add_argument(
        "--docs", type=Path, default=None, help="also write the report as DOCS/sysid.md with figures in DOCS/sysid/"
    )
    g.add_argument(
        "--render-only",
        action="store_true",
        help="only rewrite DOCS/sysid.md from the metrics stored under DOCS/sysid/ (no run; --out unused)",
    )
    g.add_argument(
        "--no-chain",
        action="store_true",
        help="skip the rigid-chain model (agents.surrogates.ChainSurrogate; skipped anyway where no link ever moves "
        "free, as under gravity)",
    )
    g.add_argument(
        "--no-predictability",
        action="store_true",
        help="skip the plant's own replays with input noise (agents.sysid.predictability) and the "
        "deadband model's free run over growing horizons",
    )
    g.add_argument("--threads", type=int, default=1, help="torch threads")
    g.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    args = ap.parse_args(argv)
    if args.render_only:
        if args.docs is None:
            ap.error("--render-only needs --docs")
        if not stored_metrics(args.docs):
            ap.error(f"--docs {args.docs}: no metrics stored under {args.docs / 'sysid'} to render from")
        return args
    if args.out is None:
        ap.error("--out is required (unless --render-only)")
    try:
        args.arm_params = parse_params(args.params)
    except ValueError as e:
        ap.error(f"--params: {e}")
    if args.world is None:
        args.world = "paper" if args.arm_params == ArmParams() else "custom"
    if not args.world.replace("-", "").replace("_", "").isalnum():
        ap.error(f"--world must be a plain name (letters, digits, - and _), got {args.world!r}")
    if (why := _bad_flag(args)) is not None:
        ap.error(why)
    return args


def _bad_flag(args: argparse.Namespace) -> str | None:
    """What is wrong with the run's flags, naming the flag, or None: every value the stages would
    refuse (or silently read as another) is caught here, before any data are generated."""
    whole = {
        "--seed": (args.seed, 0),
        "--heldout": (args.heldout, 1),
        "--max-epochs": (args.max_epochs, 1),
        "--adam-epochs": (args.adam_epochs, 1),
        "--na": (args.na, 1),
        "--dyn-hidden": (args.dyn_hidden, 1),
        "--dyn-iters": (args.dyn_iters, 1),
        "--window": (args.window, 1),
        "--db-hidden": (args.db_hidden, 1),
        "--db-iters": (args.db_iters, 0),
        "--db-window": (args.db_window, 1),
        "--replay-steps": (0 if args.replay_steps is None else args.replay_steps, 0),
        "--diagnostics": (args.diagnostics, 0),
        "--threads": (args.threads, 1),
    }
    for flag, (value, least) in whole.items():
        if value < least:
            return f"{flag} must be >= {least}, got {value}"
    if args.records < args.heldout + 2:
        return f"--records must be at least --heldout + 2 = {args.heldout + 2} (got {args.records})"
    if args.nb < args.na + 1:
        return f"--nb must be at least --na + 1 = {args.na + 1} (got {args.nb})"
    for flag, value in (
        ("--duration", args.duration),
        ("--adam-time", args.adam_time),
        ("--flip-time", args.flip_time),
    ):
        if not math.isfinite(value) or value <= 0:
            return f"{flag} must be a finite number > 0 s, got {value}"
    for flag, (lo, hi) in (("--amplitude", args.amplitude), ("--f-start", args.f_start), ("--f-end", args.f_end)):
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            return f"{flag} MIN MAX needs 0 < MIN <= MAX, both finite, got {lo:g} {hi:g}"
    steps = int(round(args.duration / args.arm_params.control_dt))
    needs = {  # the stages' least record length, in control steps (a record holds steps + 1 samples)
        f"--nb {args.nb} and --window {args.window} (the dynamic net's free runs)": args.nb + args.window,
        f"the {DEFAULT_HORIZON}-step prediction horizon the state-space models are scored on": DEFAULT_HORIZON + 1,
    }
    if args.db_iters > 0:
        needs[f"--db-window {args.db_window} (the deadband model's free runs)"] = args.db_window + 1
    for what, least in needs.items():
        if steps < least:
            return (
                f"--duration {args.duration:g} s gives records of {steps} steps of {args.arm_params.control_dt:g} s; "
                f"{what} need at least {least}: lengthen --duration or shorten the window"
            )
    try:
        chirp_config(args)
    except ValueError as e:
        return f"the data flags (--mode, --amplitude, --f-start, --f-end, --hold, --flip-time): {e}"
    for flag in ("out", "models_dir", "docs"):
        path = getattr(args, flag)
        if path is not None and path.exists() and not path.is_dir():
            return f"--{flag.replace('_', '-')} {path} exists and is not a directory"
    return None


def chirp_config(args: argparse.Namespace) -> sysid_data.ChirpConfig:
    """The excitation the flags ask for."""
    return sysid_data.ChirpConfig(
        mode=args.mode,
        n_records=args.records,
        record_duration=args.duration,
        amplitude_min=args.amplitude[0],
        amplitude_max=args.amplitude[1],
        f_start_min=args.f_start[0],
        f_start_max=args.f_start[1],
        f_end_min=args.f_end[0],
        f_end_max=args.f_end[1],
        hold=args.hold,
        flip_time=args.flip_time,
    )


def parse_params(text: str | None) -> ArmParams:
    """The ArmParams of ``--params``: a JSON object of field overrides (None: the paper's world).
    Raises ValueError naming the problem (bad JSON, not an object, unknown field, bad value)."""
    if text is None:
        return ArmParams()
    try:
        overrides = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"not valid JSON ({e}): {text!r}") from e
    if not isinstance(overrides, dict):
        raise ValueError(f"must be a JSON object of ArmParams fields, got {type(overrides).__name__}: {text!r}")
    params = ArmParams.from_any(overrides)
    params.pymunk_steps  # noqa: B018 -- a cable the plant cannot step is refused when this is read
    return params


def docs_dir(docs: Path, world: str) -> Path:
    """Where a world's metrics.json and figures are stored under DOCS: sysid/ for the paper's world,
    sysid/WORLD/ for another."""
    return docs / "sysid" if world == "paper" else docs / "sysid" / world


def render_page(docs: Path) -> Path:
    """Write DOCS/sysid.md from the stored metrics alone (``page_text``)."""
    page = docs / "sysid.md"
    replace_file(page, page_text(docs).encode())
    return page


def replace_file(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then os.replace it onto ``path``: a run
    killed while publishing leaves the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def stored_metrics(docs: Path) -> list[Path]:
    """The metrics.json files DOCS/sysid.md is rendered from: the paper's world's, then every other
    world's (DOCS/sysid/*/metrics.json, by name)."""
    main_json = docs / "sysid" / "metrics.json"
    return [main_json] * main_json.is_file() + sorted((docs / "sysid").glob("*/metrics.json"))


def model_file(kind: str, world: str) -> str:
    """File name of a surrogate of ``kind`` fitted in ``world`` (the paper's world keeps the plain name)."""
    return f"{kind}.pt" if world == "paper" else f"{kind}-{world}.pt"


def edge_fractions(ds: sysid_data.Dataset) -> dict[str, list[float]]:
    """Per cable C, B, A, the fraction of samples engaged on each edge of its deadband: "minus"
    (link angle = pulley angle - backlash/2, the cable pulling the link counter-clockwise, tension
    > 0) and "plus" (link angle = pulley angle + backlash/2, tension < 0)."""
    t = ds.extra["cable_tension"]
    return {"minus": np.mean(t > 1e-6, axis=0).tolist(), "plus": np.mean(t < -1e-6, axis=0).tolist()}


def data_stats(ds: sysid_data.Dataset, params: ArmParams) -> dict:
    """Coverage and how static the data are (cables loaded, stops, the physics-only static map)."""
    phi = ds.u - params.backlash / 2
    q = np.diff(np.concatenate([np.zeros((len(phi), 1)), phi], axis=1), axis=1)
    err = (forward_kinematics(q, params) - ds.y) ** 2
    return {
        "n_samples": int(len(ds.u)),
        "u_min": ds.u.min(axis=0).tolist(),
        "u_max": ds.u.max(axis=0).tolist(),
        "y_min": ds.y.min(axis=0).tolist(),
        "y_max": ds.y.max(axis=0).tolist(),
        "slack_fraction": float(np.mean(np.any(np.abs(ds.extra["cable_tension"]) < 1e-6, axis=1))),
        "stop_fraction": float(np.mean(np.any(np.abs(ds.extra["joint_angles"]) > params.joint_limit - 1e-3, axis=1))),
        "physics_static_mse": float(np.mean(err)),
        "physics_static_mse_per_record": [float(np.mean(err[ds.record == r])) for r in range(ds.n_records)],
        "edge_fraction": edge_fractions(ds),
    }


def surrogate_timing(static, dynamic, deadband=None, chain=None, calls: int = 1000, horizon: int = 60) -> dict:
    """Microseconds per call of the surrogates' evaluation and Jacobians (best of 5 repeats); for
    the deadband model also a free run with its sensitivities along a ``horizon``-step horizon."""
    u = np.array([0.6, 0.5, 0.4])
    y_hist = np.tile([1.5, 0.1], (dynamic.na, 1))
    u_hist = np.tile(u, (dynamic.nb, 1))
    cases = {
        "static_predict_us": lambda: static.predict(u),
        "static_jacobian_us": lambda: static.jacobian(u),
        "dynamic_step_us": lambda: dynamic.step(y_hist, u_hist),
        "dynamic_jacobians_us": lambda: dynamic.jacobians(y_hist, u_hist),
    }
    if deadband is not None:
        x = deadband.initial_state(u - deadband.backlash / 2)
        u_seq = u + 0.05 * np.sin(np.arange(horizon) / 7.0)[:, None]
        cases["deadband_step_us"] = lambda: deadband.step(x, u)
        cases["deadband_jacobians_us"] = lambda: deadband.jacobians(x, u)
    if chain is not None:
        xc = np.concatenate([u - chain.backlash / 2, np.zeros(3)])
        cases["chain_step_us"] = lambda: chain.step(xc, u)
    out: dict = {"calls": calls}
    for name, fn in cases.items():
        out[name] = min(timeit.repeat(fn, number=calls, repeat=5)) / calls * 1e6
    if deadband is not None:
        n = max(1, calls // horizon)
        out["horizon"] = horizon
        out["deadband_horizon_linearise_us"] = (
            min(timeit.repeat(lambda: deadband.linearise(x, u_seq), number=n, repeat=5)) / n * 1e6
        )
    return out


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    if args.render_only:
        page = render_page(args.docs)
        if not args.no_progress:
            print(f"wrote {page}")
        return {}
    t_start = time.perf_counter()
    torch.set_num_threads(args.threads)
    show = not args.no_progress
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    params = args.arm_params
    config = chirp_config(args)
    n_stages = 7 + len(EXPERIMENTS) + (0 if args.replay_steps == 0 else len(REFERENCES))
    stages = tqdm(total=n_stages, desc="sysid", unit="stage", disable=not show)

    # ---------------------------------------------------------------- data
    stages.set_postfix_str("chirp data")
    ds = sysid_data.generate(config, params, seed=args.seed, progress=show)
    ds.save(out / "dataset.npz")
    records = ds.records()
    n_id = args.records - args.heldout
    ident = ds.record < n_id
    u_id, y_id = ds.u[ident], ds.y[ident]
    heldout = records[n_id:]
    metrics: dict = {
        "world": args.world,
        "arm_params": params.to_dict(),
        "data": {
            **data_stats(ds, params),
            "excitation": asdict(config),
            "hold": sysid_data.hold_side(config, params),
            "dt": params.control_dt,
        },
    }
    diagnostics = {}
    if args.diagnostics > 0:
        base = {"n_records": args.diagnostics, "record_duration": args.duration}
        variants = {
            "pulley-chirps": (
                {"mode": "pulley", "amplitude_min": 0.55, "amplitude_max": 1.0, "f_end_min": 0.4, "f_end_max": 1.2},
                "independent pulley chirps of up to +-pi/2 about the hold angle, 0.4-1.2 Hz",
            ),
            "fast-band": (
                {"f_end_min": 0.6, "f_end_max": 0.8},
                "the default joint chirps with the fast edge at 0.6-0.8 Hz",
            ),
        }
        for name, (kw, what) in variants.items():
            dd = sysid_data.generate(
                sysid_data.ChirpConfig(**{**asdict(config), **base, **kw}),
                params,
                seed=args.seed + 1000,
                progress=False,
            )
            st = data_stats(dd, params)
            diagnostics[name] = {
                "what": what,
                **{k: st[k] for k in ("slack_fraction", "stop_fraction", "physics_static_mse")},
            }
    metrics["diagnostics"] = diagnostics
    stages.update(1)

    # ---------------------------------------------------------------- static experiments
    split_rng = np.random.default_rng([args.seed, 1])
    results = {}
    for i, (hidden, ratios) in enumerate(EXPERIMENTS):
        name = experiment_name(hidden, ratios)
        stages.set_postfix_str(name)
        split = divide_random(len(u_id), ratios, split_rng)
        model, res, m = fit_static(
            u_id,
            y_id,
            split,
            hidden,
            "lm",
            seed=args.seed + i,
            max_epochs=args.max_epochs,
            progress=stages if show else None,
        )
        ho = static_on_records(model, heldout, 0)
        m.update(
            heldout_records=ho,
            training={
                "method": "lm",
                "epochs": res.epochs,
                "best_epoch": res.best_epoch,
                "stop_reason": res.stop_reason,
                "seconds": res.seconds,
            },
            sizes={k: int(len(v)) for k, v in split.parts().items()},
        )
        metrics[name] = m
        results[name] = (model, split, res)
        stages.update(1)
    best = min((n for n in results if n.startswith("static-h20")), key=lambda n: metrics[n]["validation"]["mse"])
    best_model, best_split, best_res = results[best]
    metrics["best_static"] = best

    # ---------------------------------------------------------------- LM against Adam
    stages.set_postfix_str("adam")
    hidden = int(best.split("-")[1][1:])
    seed_best = args.seed + list(results).index(best)
    _, adam_res, adam_m = fit_static(
        u_id,
        y_id,
        best_split,
        hidden,
        "adam",
        seed=seed_best,
        max_epochs=args.adam_epochs,
        time_limit=args.adam_time,
        progress=stages if show else None,
    )
    lm_val = best_res.val_curve[best_res.best_epoch - 1] if best_res.best_epoch else float("inf")
    reach = next((t for v, t in zip(adam_res.val_curve, adam_res.time_curve, strict=True) if v <= lm_val), None)
    lm_test, adam_test = metrics[best]["test"]["mse"], adam_m["test"]["mse"]
    winner = "LM" if lm_test <= adam_test else "Adam"
    ratio = max(lm_test, adam_test) / max(min(lm_test, adam_test), 1e-300)
    metrics["lm_vs_adam"] = {
        "hidden": hidden,
        "split": best.split("-", 2)[2],
        "lm": {"epochs": best_res.epochs, "seconds": best_res.seconds, "test": metrics[best]["test"]},
        "adam": {
            "epochs": adam_res.epochs,
            "seconds": adam_res.seconds,
            "test": adam_m["test"],
            "lr": 1e-2,
            "max_epochs": args.adam_epochs,
            "time_limit": args.adam_time,
            "stop_reason": adam_res.stop_reason,
        },
        "adam_seconds_to_lm_val": reach,
        "winner": winner,
        "test_mse_ratio": ratio,
        "verdict": f"{winner} wins: test MSE {ratio:.1f}x lower, in {best_res.seconds:.1f} s (LM) against {adam_res.seconds:.1f} s (Adam).",
    }
    stages.update(1)

    # ---------------------------------------------------------------- dynamic model
    stages.set_postfix_str("dynamic")
    n_val = 1
    dyn_train, dyn_val = records[: n_id - n_val], records[n_id - n_val : n_id]
    dyn, dres = fit_dynamic(
        best_model,
        dyn_train,
        dyn_val,
        na=args.na,
        nb=args.nb,
        hidden=args.dyn_hidden,
        iterations=args.dyn_iters,
        window=args.window,
        seed=args.seed,
    )
    k0 = dyn.nb - 1
    dyn_name = "dynamic-narx-residual"
    dm: dict = {"architecture": dyn.architecture()}
    for part, recs in (("train", dyn_train), ("validation", dyn_val), ("test", heldout)):
        dm[part] = free_run_metrics(dyn, recs)
        dm[part + "_one_step"] = one_step_metrics(dyn, recs)
        dm[part + "_static"] = static_on_records(best_model, recs, k0)
    dm["training"] = {
        "method": "adam, free run",
        "iterations": dres.iterations,
        "best_iteration": dres.best_iteration,
        "seconds": dres.seconds,
        "window": args.window,
        "val_curve": dres.val_curve,
    }
    dm["static_on_test_records"] = {k: dm["test_static"][k] for k in ("mse", "r")}
    metrics[dyn_name] = dm
    u_te, y_te = heldout[0]
    trace = {
        "trace_plant": y_te[k0 + 1 :],
        "trace_static": best_model.predict(u_te[k0 + 1 :]),
        "trace_dynamic": dyn.simulate(y_te[k0 - dyn.na + 1 : k0 + 1], u_te[k0 + 1 :], u0_hist=u_te[1 : k0 + 1]),
    }
    stages.update(1)

    # ---------------------------------------------------------------- deadband state-space model
    deadband = None
    srecs = state_records(ds)
    db_train, db_val, db_test = srecs[: n_id - n_val], srecs[n_id - n_val : n_id], srecs[n_id:]
    if args.db_iters > 0:
        stages.set_postfix_str("deadband")
        deadband, db_res, physics_only = fit_deadband(
            params,
            db_train,
            db_val,
            hidden=args.db_hidden,
            iterations=args.db_iters,
            window=args.db_window,
            seed=args.seed,
        )
        db: dict = {"architecture": deadband.architecture()}
        for part, recs in (("train", db_train), ("validation", db_val), ("test", db_test)):
            db[part] = deadband_metrics(deadband, recs)
            db[part + "_static"] = static_on_records(best_model, [r[:2] for r in recs], 0)
        db["static_on_test_records"] = {k: db["test_static"][k] for k in ("mse", "r")}
        db["test_physics_only"] = deadband_metrics(physics_only, db_test)
        db["test_horizon"] = horizon_metrics(deadband, best_model, db_test, DEFAULT_HORIZON)
        db["training"] = {
            "method": "adam, free run",
            "iterations": db_res.iterations,
            "best_iteration": db_res.best_iteration,
            "seconds": db_res.seconds,
            "window": args.db_window,
            "val_curve": db_res.val_curve,
        }
        metrics["dynamic-deadband"] = db
        trace["deadband_plant"] = y_te[1:]
        trace["deadband_static"] = best_model.predict(u_te[1:])
        trace["deadband"] = free_run(deadband, db_test[0])
        trace["deadband_physics_only"] = free_run(physics_only, db_test[0])

    # ---------------------------------------------------------------- rigid-chain model
    chain = None
    if not args.no_chain:
        stages.set_postfix_str("chain")
        t_chain = time.perf_counter()
        try:
            chain, chain_info = fit_chain(params, db_train)
        except ValueError as e:  # a world whose links never move free (gravity holds them on their edges)
            metrics["chain_skipped"] = str(e)
    if chain is not None:
        chain_info["seconds"] = time.perf_counter() - t_chain
        ch: dict = {"architecture": chain.architecture(), "identification": chain_info}
        y_of = {}
        for part, recs in (("train", db_train), ("validation", db_val), ("test", db_test)):
            y_of[part] = chain_free_run(chain, recs)
            ch[part] = fit_metrics(y_of[part], np.vstack([r[1][1:] for r in recs]))
            ch[part + "_static"] = static_on_records(best_model, [r[:2] for r in recs], 0)
        ch["static_on_test_records"] = {k: ch["test_static"][k] for k in ("mse", "r")}
        ch["test_horizon"] = horizon_metrics(chain, best_model, db_test, DEFAULT_HORIZON)
        metrics["dynamic-chain"] = ch
        trace["chain"] = y_of["test"][: len(db_test[0][0]) - 1]

    # ---------------------------------------------------------------- predictability
    if not args.no_predictability:
        stages.set_postfix_str("predictability")
        pred = plant_sensitivity(params, records, range(n_id, args.records), seed=args.seed)
        pred["static_on_test_records"] = static_on_records(best_model, heldout, 0)
        if deadband is not None:
            pred["horizon_curve"] = horizon_curve(deadband, best_model, db_test)
        if chain is not None:
            pred["horizon_curve_chain"] = horizon_curve(chain, best_model, db_test)
        if params.gravity == 0 and config.mode == "joint" and sysid_data.hold_side(config, params) != "feedback":
            # the same replays of data taken the way the tasks are tracked: why that is not the default
            alt_config = sysid_data.ChirpConfig(**{**asdict(config), "hold": "feedback", "n_records": 4})
            alt = sysid_data.generate(alt_config, params, seed=args.seed + 1000, progress=False)
            alt_sens = plant_sensitivity(
                params, alt.records(), range(alt.n_records), noise=(1e-6, 1e-4), seed=args.seed
            )
            pred["feedback_hold"] = {
                "n_records": alt.n_records,
                "levels": [
                    {k: lv[k] for k in ("eps", "test", "median_time_to_departure_s")} for lv in alt_sens["levels"]
                ],
            }
        metrics["predictability"] = pred
    stages.update(1)

    # ---------------------------------------------------------------- replays
    replays = {}
    if args.replay_steps != 0:
        for name in REFERENCES:
            stages.set_postfix_str(f"replay {name}")
            rep = replay(name, params, best_model, dyn, steps=args.replay_steps)
            replays[name] = rep
            stages.update(1)
    metrics["replay"] = {
        n: {k: r[k] for k in ("gaps", "ik_points_nudged", "rate_limited_steps", "u_range")} for n, r in replays.items()
    }

    # ---------------------------------------------------------------- models, targets, report
    stages.set_postfix_str("report")
    models_dir = args.models_dir or out / "models"
    common = {
        "arm_params": params.to_dict(),
        "dataset": {
            "excitation": asdict(config),
            "seed": args.seed,
            "n_samples": int(len(ds.u)),
            "identification_records": n_id,
        },
        "git_revision": ds.metadata["git_revision"],
        "command": "python -m agents.sysid "
        + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])),
    }
    save_surrogate(
        best_model,
        models_dir / model_file("static", args.world),
        {
            **common,
            "experiment": best,
            "metrics": {k: metrics[best][k] for k in ("train", "validation", "test", "heldout_records")},
        },
    )
    save_surrogate(
        dyn,
        models_dir / model_file("dynamic", args.world),
        {
            **common,
            "experiment": dyn_name,
            "metrics": {k: dm[k] for k in ("train", "validation", "test", "test_one_step")},
        },
    )
    for kind, model in (("deadband", deadband), ("chain", chain)):
        if model is not None:  # the state-space models, scored as free runs beside the static map
            scored = metrics[f"dynamic-{kind}"]
            save_surrogate(
                model,
                models_dir / model_file(kind, args.world),
                {
                    **common,
                    "experiment": f"dynamic-{kind}",
                    "metrics": {k: scored[k] for k in ("train", "validation", "test", "static_on_test_records")},
                },
            )
    metrics["timing"] = surrogate_timing(best_model, dyn, deadband, chain)
    best_test = metrics[best]["test"]
    dyn_test = dm["test"]["mse"]
    dyn_static_same = dm["test_static"]["mse"]
    elapsed = time.perf_counter() - t_start
    best_dyn = min((k for k in metrics if k.startswith("dynamic-")), key=lambda k: metrics[k]["validation"]["mse"])
    metrics["best_dynamic"] = best_dyn
    bd = metrics[best_dyn]
    metrics["targets"] = [
        {
            "target": "best static 20-neuron test MSE <= 3.0e-4 m^2",
            "measured": f"{best_test['mse']:.3e} ({best})",
            "met": best_test["mse"] <= 3.0e-4,
        },
        {
            "target": "best static 20-neuron test R >= 0.9998",
            "measured": f"{best_test['r']:.8f}",
            "met": best_test["r"] >= 0.9998,
        },
        {
            "target": "dynamic free-run test MSE <= best static test MSE / 5",
            "measured": f"{dyn_test:.3e} vs {best_test['mse']:.3e} / 5 = {best_test['mse'] / 5:.3e} (static on the same held-out samples: {dyn_static_same:.3e})",
            "met": dyn_test <= best_test["mse"] / 5,
        },
        {
            "target": "best dynamic free-run test MSE <= static on the same test records / 5",
            "measured": f"{bd['test']['mse']:.3e} ({best_dyn}) vs {bd['static_on_test_records']['mse']:.3e} / 5 = "
            f"{bd['static_on_test_records']['mse'] / 5:.3e}",
            "met": bd["test"]["mse"] <= bd["static_on_test_records"]["mse"] / 5,
        },
        {
            "target": "whole run <= 120 s",
            "measured": f"{elapsed:.1f} s (before the report is written)",
            "met": elapsed <= 120,
        },
    ]
    metrics["run"] = {
        "seconds": elapsed,
        "seed": args.seed,
        "git_revision": ds.metadata["git_revision"],
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "arm_params"},
    }
    view = SimpleNamespace(u=ds.u, y=ds.y, record=ds.record, metadata=ds.metadata, u_ident=u_id, y_ident=y_id)
    metrics["figures"] = figures(out / "figures", view, best, best_model, best_split, trace, replays)
    if "predictability" in metrics:
        metrics["figures"].append(predictability_figure(out / "figures", metrics["predictability"], params.control_dt))
    metrics["command"] = common["command"]
    report = markdown if args.world == "paper" else world_section
    (out / "report.md").write_text(report(metrics, "figures"))
    if args.docs is not None:
        stored = docs_dir(args.docs, args.world)
        stored.mkdir(parents=True, exist_ok=True)
        # figures, then the metrics they belong to, then the page rendered from those
        for name in metrics["figures"]:
            replace_file(stored / name, (out / "figures" / name).read_bytes())
        replace_file(stored / "metrics.json", (jsonio.dumps(metrics, indent=1) + "\n").encode())
        render_page(args.docs)
    (out / "metrics.json").write_text(jsonio.dumps(metrics, indent=1) + "\n")
    stages.update(stages.total - stages.n)
    stages.close()
    if show:
        for t in metrics["targets"]:
            print(f"{'met' if t['met'] else 'NOT MET'}: {t['target']}: {t['measured']}")
        print(f"wrote {out / 'metrics.json'}, {out / 'report.md'}, {models_dir}")
    return metrics


if __name__ == "__main__":
    main()
