"""The system identification as named stages over one context.

Each stage takes the ``Run`` the stages before it filled in and returns it with its own part added
(its models and its entries of ``metrics``); ``run`` calls them in order under one progress bar.
The stages write data only: the dataset, the models, the figures and ``metrics``; the pages are
rendered from ``metrics`` by the reports wing (``agents.sysid.cli`` publishes them).

=================  ==================================================================
stage              adds
=================  ==================================================================
chirp data         ``ds`` (saved as OUT/dataset.npz), its records and splits; data stats
static             the paper's three LM experiments (Table 2), the best 20-neuron net
adam               LM against Adam on the best net's split
dynamic            the NARX residual model, trained in free run
deadband           the deadband state-space model (``--db-iters 0`` skips it)
chain              the rigid-chain model (``--no-chain`` skips it, as do worlds with no free link)
predictability     the plant's own replays with input noise, free runs by horizon
replay             the paper's references open loop through the plant and the surrogates
models             the surrogates saved with their metadata, their evaluation cost
targets            the run's targets and its record (seconds, seed, revision, flags)
figures            OUT/figures/*.png
=================  ==================================================================
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from agents.surrogates import ChainSurrogate, DeadbandSurrogate, DynamicSurrogate, StaticSurrogate, save_surrogate
from agents.sysid import data as sysid_data
from agents.sysid.chain import chain_free_run, fit_chain
from agents.sysid.deadband import TRAINING as DEADBAND_TRAINING
from agents.sysid.deadband import StateRecord, deadband_metrics, fit_deadband, free_run, horizon_metrics, state_records
from agents.sysid.dynamic import (
    DynamicResult,
    FreeRun,
    Record,
    fit_dynamic,
    free_run_metrics,
    one_step_metrics,
    static_on_records,
)
from agents.sysid.figures import figures, predictability_figure
from agents.sysid.lm import TrainResult
from agents.sysid.metrics import DEFAULT_HORIZON, fit_metrics
from agents.sysid.predictability import horizon_curve, plant_sensitivity
from agents.sysid.replay import REFERENCES, replay
from agents.sysid.static import Split, divide_random, fit_static
from agents.sysid.timing import surrogate_timing
from cdra_gym.physics import ArmParams

EXPERIMENTS = ((10, (0.70, 0.15, 0.15)), (20, (0.80, 0.10, 0.10)), (20, (0.70, 0.15, 0.15)))
"""The paper's three experiments (section 2.3): hidden neurons and train/validation/test ratios."""

VALIDATION_RECORDS = 1
"""The last identification records, which validate the dynamic models' free runs (early stopping)."""

DYNAMIC = "dynamic-narx-residual"
"""The metrics key (and experiment name) of the NARX dynamic surrogate."""


def experiment_name(hidden: int, ratios: tuple[float, float, float]) -> str:
    return f"static-h{hidden}-" + "/".join(str(round(r * 100)) for r in ratios)


def model_file(kind: str, world: str) -> str:
    """File name of a surrogate of ``kind`` fitted in ``world`` (the paper's world keeps the plain name)."""
    return f"{kind}.pt" if world == "paper" else f"{kind}-{world}.pt"


@dataclass
class Run:
    """What the stages share: the checked flags, then what each stage adds (None until it has run)."""

    args: argparse.Namespace
    """The flags, as ``agents.sysid.cli.parse_args`` checked them (``args.arm_params`` the world)."""
    config: sysid_data.ChirpConfig
    command: str
    """The command line of the run, as stored with its models and metrics."""
    bar: Any
    """The run's progress bar (tqdm); stages with parts set its postfix and step it."""
    t_start: float = field(default_factory=time.perf_counter)
    metrics: dict = field(default_factory=dict)
    """Everything measured, in the order of metrics.json."""
    ds: sysid_data.Dataset | None = None
    records: list[Record] = field(default_factory=list)
    n_id: int = 0
    """Records used for fitting; the rest are held out of every fit."""
    u_id: np.ndarray | None = None
    y_id: np.ndarray | None = None
    static: dict[str, tuple[StaticSurrogate, Split, TrainResult]] = field(default_factory=dict)
    """Per static experiment: (model, split, training result)."""
    best: str = ""
    """The static experiment the later stages build on (the 20-neuron one with the lower validation MSE)."""
    dynamic: DynamicSurrogate | None = None
    state_records: tuple[list[StateRecord], list[StateRecord], list[StateRecord]] = ([], [], [])
    """The records with their measured states: train, validation, test."""
    deadband: DeadbandSurrogate | None = None
    chain: ChainSurrogate | None = None
    trace: dict[str, np.ndarray] = field(default_factory=dict)
    """The held-out record through the plant and each model, for the figures."""
    replays: dict[str, dict] = field(default_factory=dict)

    @property
    def params(self) -> ArmParams:
        return self.args.arm_params

    @property
    def out(self) -> Path:
        return self.args.out

    @property
    def show(self) -> bool:
        return not self.args.no_progress

    @property
    def heldout(self) -> list[Record]:
        return self.records[self.n_id :]

    @property
    def best_model(self) -> StaticSurrogate:
        return self.static[self.best][0]


@dataclass(frozen=True)
class Stage:
    """A named step of the run: ``fn`` adds its part to the context; ``steps`` is its share of the
    progress bar, given the flags."""

    name: str
    fn: Callable[[Run], Run]
    steps: Callable[[argparse.Namespace], int] = lambda args: 1


# ---------------------------------------------------------------- data
def chirp_data(run: Run) -> Run:
    args, params, config = run.args, run.params, run.config
    ds = sysid_data.generate(config, params, seed=args.seed, progress=run.show)
    ds.save(run.out / "dataset.npz")
    run.ds, run.records, run.n_id = ds, ds.records(), args.records - args.heldout
    n_id, n_val = run.n_id, VALIDATION_RECORDS
    srecs = state_records(ds)
    run.state_records = (srecs[: n_id - n_val], srecs[n_id - n_val : n_id], srecs[n_id:])
    ident = ds.record < n_id
    run.u_id, run.y_id = ds.u[ident], ds.y[ident]
    run.metrics.update(
        world=args.world,
        arm_params=params.to_dict(),
        data={
            **sysid_data.data_stats(ds, params),
            "excitation": asdict(config),
            "hold": sysid_data.hold_side(config, params),
            "dt": params.control_dt,
        },
    )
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
            st = sysid_data.data_stats(dd, params)
            diagnostics[name] = {
                "what": what,
                **{k: st[k] for k in ("slack_fraction", "stop_fraction", "physics_static_mse")},
            }
    run.metrics["diagnostics"] = diagnostics
    return run


# ---------------------------------------------------------------- static experiments
def static_experiments(run: Run) -> Run:
    args, metrics = run.args, run.metrics
    split_rng = np.random.default_rng([args.seed, 1])
    for i, (hidden, ratios) in enumerate(EXPERIMENTS):
        name = experiment_name(hidden, ratios)
        run.bar.set_postfix_str(name)
        split = divide_random(len(run.u_id), ratios, split_rng)
        model, res, m = fit_static(
            run.u_id,
            run.y_id,
            split,
            hidden,
            "lm",
            seed=args.seed + i,
            max_epochs=args.max_epochs,
            progress=run.bar if run.show else None,
        )
        ho = static_on_records(model, run.heldout, 0)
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
        run.static[name] = (model, split, res)
        run.bar.update(1)
    run.best = min((n for n in run.static if n.startswith("static-h20")), key=lambda n: metrics[n]["validation"]["mse"])
    metrics["best_static"] = run.best
    return run


# ---------------------------------------------------------------- LM against Adam
def lm_against_adam(run: Run) -> Run:
    args, metrics, best = run.args, run.metrics, run.best
    _, best_split, best_res = run.static[best]
    hidden = int(best.split("-")[1][1:])
    seed_best = args.seed + list(run.static).index(best)
    _, adam_res, adam_m = fit_static(
        run.u_id,
        run.y_id,
        best_split,
        hidden,
        "adam",
        seed=seed_best,
        max_epochs=args.adam_epochs,
        time_limit=args.adam_time,
        progress=run.bar if run.show else None,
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
    return run


def _free_run_record(res: DynamicResult, training: FreeRun) -> dict:
    """A free-run training's record in metrics.json."""
    return {
        "method": "adam, free run",
        "iterations": res.iterations,
        "best_iteration": res.best_iteration,
        "seconds": res.seconds,
        "window": training.window,
        "val_curve": res.val_curve,
    }


# ---------------------------------------------------------------- dynamic model
def dynamic_model(run: Run) -> Run:
    args, records, n_id, best_model = run.args, run.records, run.n_id, run.best_model
    n_val = VALIDATION_RECORDS
    dyn_train, dyn_val = records[: n_id - n_val], records[n_id - n_val : n_id]
    training = FreeRun(iterations=args.dyn_iters, window=args.window, seed=args.seed)
    dyn, dres = fit_dynamic(
        best_model, dyn_train, dyn_val, na=args.na, nb=args.nb, hidden=args.dyn_hidden, training=training
    )
    k0 = dyn.nb - 1
    dm: dict = {"architecture": dyn.architecture()}
    for part, recs in (("train", dyn_train), ("validation", dyn_val), ("test", run.heldout)):
        dm[part] = free_run_metrics(dyn, recs)
        dm[part + "_one_step"] = one_step_metrics(dyn, recs)
        dm[part + "_static"] = static_on_records(best_model, recs, k0)
    dm["training"] = _free_run_record(dres, training)
    dm["static_on_test_records"] = {k: dm["test_static"][k] for k in ("mse", "r")}
    run.metrics[DYNAMIC] = dm
    run.dynamic = dyn
    u_te, y_te = run.heldout[0]
    run.trace = {
        "trace_plant": y_te[k0 + 1 :],
        "trace_static": best_model.predict(u_te[k0 + 1 :]),
        "trace_dynamic": dyn.simulate(y_te[k0 - dyn.na + 1 : k0 + 1], u_te[k0 + 1 :], u0_hist=u_te[1 : k0 + 1]),
    }
    return run


# ---------------------------------------------------------------- deadband state-space model
def deadband_model(run: Run) -> Run:
    args, best_model = run.args, run.best_model
    db_train, db_val, db_test = run.state_records
    if args.db_iters <= 0:
        return run
    training = replace(DEADBAND_TRAINING, iterations=args.db_iters, window=args.db_window, seed=args.seed)
    deadband, db_res, physics_only = fit_deadband(
        run.params, db_train, db_val, hidden=args.db_hidden, training=training
    )
    db: dict = {"architecture": deadband.architecture()}
    for part, recs in (("train", db_train), ("validation", db_val), ("test", db_test)):
        db[part] = deadband_metrics(deadband, recs)
        db[part + "_static"] = static_on_records(best_model, [r[:2] for r in recs], 0)
    db["static_on_test_records"] = {k: db["test_static"][k] for k in ("mse", "r")}
    db["test_physics_only"] = deadband_metrics(physics_only, db_test)
    db["test_horizon"] = horizon_metrics(deadband, best_model, db_test, DEFAULT_HORIZON)
    db["training"] = _free_run_record(db_res, training)
    run.metrics["dynamic-deadband"] = db
    run.deadband = deadband
    u_te, y_te = run.heldout[0]
    run.trace["deadband_plant"] = y_te[1:]
    run.trace["deadband_static"] = best_model.predict(u_te[1:])
    run.trace["deadband"] = free_run(deadband, db_test[0])
    run.trace["deadband_physics_only"] = free_run(physics_only, db_test[0])
    return run


# ---------------------------------------------------------------- rigid-chain model
def chain_model(run: Run) -> Run:
    if run.args.no_chain:
        return run
    db_train, db_val, db_test = run.state_records
    t_chain = time.perf_counter()
    try:
        chain, chain_info = fit_chain(run.params, db_train)
    except ValueError as e:  # a world whose links never move free (gravity holds them on their edges)
        run.metrics["chain_skipped"] = str(e)
        return run
    chain_info["seconds"] = time.perf_counter() - t_chain
    ch: dict = {"architecture": chain.architecture(), "identification": chain_info}
    y_of = {}
    for part, recs in (("train", db_train), ("validation", db_val), ("test", db_test)):
        y_of[part] = chain_free_run(chain, recs)
        ch[part] = fit_metrics(y_of[part], np.vstack([r[1][1:] for r in recs]))
        ch[part + "_static"] = static_on_records(run.best_model, [r[:2] for r in recs], 0)
    ch["static_on_test_records"] = {k: ch["test_static"][k] for k in ("mse", "r")}
    ch["test_horizon"] = horizon_metrics(chain, run.best_model, db_test, DEFAULT_HORIZON)
    run.metrics["dynamic-chain"] = ch
    run.chain = chain
    run.trace["chain"] = y_of["test"][: len(db_test[0][0]) - 1]
    return run


# ---------------------------------------------------------------- predictability
def predictability(run: Run) -> Run:
    args, params, config, best_model = run.args, run.params, run.config, run.best_model
    if args.no_predictability:
        return run
    db_test = run.state_records[2]
    pred = plant_sensitivity(params, run.records, range(run.n_id, args.records), seed=args.seed)
    pred["static_on_test_records"] = static_on_records(best_model, run.heldout, 0)
    if run.deadband is not None:
        pred["horizon_curve"] = horizon_curve(run.deadband, best_model, db_test)
    if run.chain is not None:
        pred["horizon_curve_chain"] = horizon_curve(run.chain, best_model, db_test)
    if params.gravity == 0 and config.mode == "joint" and sysid_data.hold_side(config, params) != "feedback":
        # the same replays of data taken the way the tasks are tracked: why that is not the default
        alt_config = sysid_data.ChirpConfig(**{**asdict(config), "hold": "feedback", "n_records": 4})
        alt = sysid_data.generate(alt_config, params, seed=args.seed + 1000, progress=False)
        alt_sens = plant_sensitivity(params, alt.records(), range(alt.n_records), noise=(1e-6, 1e-4), seed=args.seed)
        pred["feedback_hold"] = {
            "n_records": alt.n_records,
            "levels": [{k: lv[k] for k in ("eps", "test", "median_time_to_departure_s")} for lv in alt_sens["levels"]],
        }
    run.metrics["predictability"] = pred
    return run


# ---------------------------------------------------------------- replays
def replays(run: Run) -> Run:
    if run.args.replay_steps != 0:
        for name in REFERENCES:
            run.bar.set_postfix_str(f"replay {name}")
            run.replays[name] = replay(name, run.params, run.best_model, run.dynamic, steps=run.args.replay_steps)
            run.bar.update(1)
    run.metrics["replay"] = {
        n: {k: r[k] for k in ("gaps", "ik_points_nudged", "rate_limited_steps", "u_range")}
        for n, r in run.replays.items()
    }
    return run


# ---------------------------------------------------------------- models
def models_dir(args: argparse.Namespace) -> Path:
    """Where the run saves its surrogates."""
    return args.models_dir or args.out / "models"


def save_models(run: Run) -> Run:
    args, metrics, best, ds = run.args, run.metrics, run.best, run.ds
    common = {
        "arm_params": run.params.to_dict(),
        "dataset": {
            "excitation": asdict(run.config),
            "seed": args.seed,
            "n_samples": int(len(ds.u)),
            "identification_records": run.n_id,
        },
        "git_revision": ds.metadata["git_revision"],
        "command": run.command,
    }
    folder = models_dir(args)
    save_surrogate(
        run.best_model,
        folder / model_file("static", args.world),
        {
            **common,
            "experiment": best,
            "metrics": {k: metrics[best][k] for k in ("train", "validation", "test", "heldout_records")},
        },
    )
    save_surrogate(
        run.dynamic,
        folder / model_file("dynamic", args.world),
        {
            **common,
            "experiment": DYNAMIC,
            "metrics": {k: metrics[DYNAMIC][k] for k in ("train", "validation", "test", "test_one_step")},
        },
    )
    for kind, model in (("deadband", run.deadband), ("chain", run.chain)):
        if model is not None:  # the state-space models, scored as free runs beside the static map
            scored = metrics[f"dynamic-{kind}"]
            save_surrogate(
                model,
                folder / model_file(kind, args.world),
                {
                    **common,
                    "experiment": f"dynamic-{kind}",
                    "metrics": {k: scored[k] for k in ("train", "validation", "test", "static_on_test_records")},
                },
            )
    metrics["timing"] = surrogate_timing(run.best_model, run.dynamic, run.deadband, run.chain)
    return run


# ---------------------------------------------------------------- targets and the run's record
def targets(run: Run) -> Run:
    args, metrics, best = run.args, run.metrics, run.best
    dm = metrics[DYNAMIC]
    best_test = metrics[best]["test"]
    dyn_test = dm["test"]["mse"]
    dyn_static_same = dm["test_static"]["mse"]
    elapsed = time.perf_counter() - run.t_start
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
        "git_revision": run.ds.metadata["git_revision"],
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "arm_params"},
    }
    return run


# ---------------------------------------------------------------- figures
def draw_figures(run: Run) -> Run:
    ds, metrics, out = run.ds, run.metrics, run.out
    best_model, best_split, _ = run.static[run.best]
    view = SimpleNamespace(u=ds.u, y=ds.y, record=ds.record, metadata=ds.metadata, u_ident=run.u_id, y_ident=run.y_id)
    metrics["figures"] = figures(out / "figures", view, run.best, best_model, best_split, run.trace, run.replays)
    if "predictability" in metrics:
        metrics["figures"].append(
            predictability_figure(out / "figures", metrics["predictability"], run.params.control_dt)
        )
    metrics["command"] = run.command
    return run


STAGES: tuple[Stage, ...] = (
    Stage("chirp data", chirp_data),
    Stage("static", static_experiments, lambda args: len(EXPERIMENTS)),
    Stage("adam", lm_against_adam),
    Stage("dynamic", dynamic_model),
    Stage("deadband", deadband_model, lambda args: 0),
    Stage("chain", chain_model, lambda args: 0),
    Stage("predictability", predictability),
    Stage("replay", replays, lambda args: 0 if args.replay_steps == 0 else len(REFERENCES)),
    Stage("models", save_models),
    Stage("targets", targets),
    Stage("figures", draw_figures),
)
"""The run, in order; each stage reads what the ones before it added."""


def command_line(argv: Sequence[str] | None) -> str:
    """The run's command as stored with its results (``argv`` None: this process's arguments)."""
    return "python -m agents.sysid " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))


def run(
    args: argparse.Namespace,
    config: sysid_data.ChirpConfig,
    argv: Sequence[str] | None = None,
    stages: Sequence[Stage] = STAGES,
) -> Run:
    """Run ``stages`` in order on the checked flags ``args`` and the excitation they ask for
    (``agents.sysid.cli.parse_args`` and ``chirp_config``); ``argv`` is the command line recorded."""
    t_start = time.perf_counter()
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    total = sum(stage.steps(args) for stage in stages)
    bar = tqdm(total=total, desc="sysid", unit="stage", disable=args.no_progress)
    ctx = Run(args=args, config=config, command=command_line(argv), bar=bar, t_start=t_start)
    done = 0
    for stage in stages:
        bar.set_postfix_str(stage.name)
        ctx = stage.fn(ctx)
        done += stage.steps(args)
        bar.update(done - bar.n)
    bar.close()
    return ctx
