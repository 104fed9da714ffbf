"""NN-MPC results for docs/mpc.md: the paper tasks on both plants and presets, reach, robustness,
random references.

``python -m benchmarks.mpc_report`` runs every closed loop below once (deterministic: seed 0, the
shipped surrogates) and stores its data (results.json) and figures in docs/mpc/; ``python -m
benchmarks.mpc_speed`` stores the timing beside them (speed.json). Each then writes docs/mpc.md whole,
rendered from the data stored there (``benchmarks.reports.mpc.page_text``): this section between the ``mpc_report``
markers, then the timing section. ``--doc PAGE`` writes PAGE and mpc/ beside it instead, and nothing else;
``--steps N`` cuts every closed loop to N steps (a smoke run: the page states the lengths it ran).

The figures are drawn into a temporary directory while the loops run; only when every loop has
finished are they moved into place, then results.json, then the page, each file by os.replace, so
that a run killed or failing on the way leaves the published page and its data as they were.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.argtypes import int_at_least
from benchmarks.mpc_speed import DOC, add_page_arguments, check_doc, data_dir
from benchmarks.pages import replace_text
from benchmarks.reports.mpc import HORIZONTAL_AGENTS, RESULTS, load_results, num_text, page_text, rad_text, render
from cdra_gym.paper import TASKS as PAPER_TASKS
from cdra_gym.tasks import TASKS

FIG_DIR = data_dir(DOC)
"""The published data and figures of docs/mpc.md."""
HORIZONTAL_CHANGES = {
    "none": {},
    "payload 0.5 kg": {"payload_mass": 0.5},
    "backlash 0.5 rad": {"backlash": 0.5},
    "backlash 1.4 rad": {"backlash": 1.4},
    "cable k 1e3, c 10": {"cable_stiffness": 1e3, "cable_damping": 10.0},
    "joint damping x10": {"joint_damping": 0.02},
}
"""Horizontal-world plants the deadband surrogate was not fitted on (the nominal's fields changed)."""
ROBUSTNESS = {
    "payload 0.05 kg": {"payload_mass": 0.05},
    "payload 0.1 kg": {"payload_mass": 0.1},
    "cable stiffness x0.1": {"cable_stiffness": 1e4},
    "backlash pi/4": {"backlash": math.pi / 4},
    "backlash pi/2": {"backlash": math.pi / 2},
}


def _ratio(zeta: float, stiffness: float, **extra: float) -> dict[str, float]:
    """ArmParams overrides for a cable of this stiffness at this damping ratio (link A's, as
    ``ArmParams.cable_damping_ratio`` defines it)."""
    from cdra_gym.physics import ArmParams

    moment = ArmParams(**extra).payload_link_moment
    return {"cable_stiffness": stiffness, "cable_damping": zeta * 2 * math.sqrt(stiffness * moment), **extra}


SWEEP = {
    "none (the paper's plant)": {},
    "payload 0.5 kg": {"payload_mass": 0.5},
    "backlash 0": {"backlash": 0.0},
    "backlash pi/2": {"backlash": math.pi / 2},
    "gravity 0": {"gravity": 0.0},
    "gravity 4.9": {"gravity": 4.905},
    "k 50, c 0.5": {"cable_stiffness": 50.0, "cable_damping": 0.5},
    "k 50, ratio 0.1": _ratio(0.1, 50.0),
    "k 50, ratio 1": _ratio(1.0, 50.0),
    "k 50, ratio 50": _ratio(50.0, 50.0),
    "k 1e3, ratio 0.1": _ratio(0.1, 1e3),
    "k 1e4, ratio 0.1": _ratio(0.1, 1e4),
    "k 1e6, ratio 1": _ratio(1.0, 1e6),
    "k 1e6, ratio 50": _ratio(50.0, 1e6),
    "k 50, ratio 0.1, payload 0.5 kg": _ratio(0.1, 50.0, payload_mass=0.5),
    "k 50, ratio 0.1, gravity 0": _ratio(0.1, 50.0, gravity=0.0),
    "k 1e6, ratio 0.1": _ratio(0.1, 1e6),
    "k 1e6, ratio 0.1, backlash 0": _ratio(0.1, 1e6, backlash=0.0),
    "k 50, ratio 0.1, payload 0.5 kg, backlash pi/2": _ratio(0.1, 50.0, payload_mass=0.5, backlash=math.pi / 2),
}
"""Plant changes across the ranges the NN-MPC must stand (payload 0 to 0.5 kg, cable stiffness 50 to
1e6 N m/rad at damping ratios 0.1 to 50, backlash 0 to pi/2, gravity 0 to 9.81), both paper tasks."""
OLD_LOOP = {"disturbance_gain": 0.1, "fallback_error": None}
"""The loop before the plant-derived estimator gain and the safeguard (cdra-gym 0.2.0)."""
OLD_LOOP_CASES = ("k 50, c 0.5", "k 1e3, ratio 0.1", "k 1e6, ratio 50")
"""Where that loop is rerun, to show why it changed."""


def error_growth(ep: Any) -> float:
    """RMS tracking error over the last quarter of an episode over that of its second quarter: above 1
    the error grew (a growing oscillation shows as a ratio well above 1 with a large late error)."""
    err = np.linalg.norm(ep.ref_pos[1:] - ep.ee_pos[1:], axis=1)
    q = len(err) // 4
    if q == 0:  # fewer than 4 steps (a smoke run): no quarters to compare
        return float("nan")
    late, early = np.sqrt(np.mean(err[3 * q :] ** 2)), np.sqrt(np.mean(err[q : 2 * q] ** 2))
    return float(late / max(early, 1e-9))


def _ik_pi(task: str, params: dict[str, Any], steps: int | None = None) -> dict[str, Any]:
    import gymnasium as gym

    from agents.classical import IKPIAgent
    from cdra_gym.evaluation import run_episode

    ep = run_episode(gym.make(PAPER_TASKS[task], params=params), IKPIAgent(), seed=0, max_steps=steps)
    m = ep.metrics()
    m["error_growth"] = error_growth(ep)
    print(f"{task:8s} ik-pi     {params} mse {m['mse']:.3g} max {m['max_error_mm']:.1f} mm", flush=True)
    return m


def reach_needed(task: str) -> dict[str, float]:
    """Pulley angles that hold each reference point (IK within the joint limits, warm-started; the
    links hang backlash/2 below their pulleys): the largest |u| and the share of points beyond pi/3."""
    from cdra_gym.physics import ArmParams, path_holding_angles

    p = ArmParams()
    ref = TASKS[task].reference(p)
    _, u = path_holding_angles(ref[1::10], p, strict=True)
    reached = np.all(np.isfinite(u), axis=1)
    missed, u = int(np.sum(~reached)), u[reached]
    return {
        "max_abs_u": float(np.abs(u).max()),
        "share_beyond_pi_3": float(np.mean(np.abs(u).max(axis=1) > p.joint_limit + 1e-9)),
        "ik_missed": missed,
        "points": len(ref[1::10]),
    }


def _run(
    task: str, plant: str, surrogate: Any, static: Any, fig: str | None = None, fig_dir: Path = FIG_DIR, **kw: Any
) -> dict[str, Any]:
    """One closed loop (``kw``: MPCConfig and RunSpec fields); with ``fig``, its metrics.json and figures
    go to ``fig_dir``/``fig``."""
    from agents.nn_mpc.controller import MPCConfig
    from agents.nn_mpc.run import RunSpec, run, write_outputs

    cfg_keys = set(MPCConfig.__dataclass_fields__)
    cfg = MPCConfig(**{k: v for k, v in kw.items() if k in cfg_keys})
    spec_kw = {k: v for k, v in kw.items() if k not in cfg_keys}
    spec = RunSpec(task=task, plant=plant, config=cfg, **spec_kw)
    t0 = time.perf_counter()
    m, ep = run(spec, surrogate=surrogate, static_surrogate=static)
    m["wall_s"] = time.perf_counter() - t0
    m["error_growth"] = error_growth(ep)
    m["share_at_u_bound"] = float(
        np.mean(np.isclose(np.abs(ep.pulley_angles[1:]).max(axis=1), cfg.qp_settings(_params(spec)).u_max, atol=1e-6))
    )
    if fig:
        write_outputs(fig_dir / fig, m, ep, title=fig.replace("_", ", "))
        m["figures"] = f"mpc/{fig}"
    print(f"{task:8s} {plant:9s} {kw} mse {m['mse']:.3g} max {m['max_error_mm']:.1f} mm", flush=True)
    return m


def _jsonable(res: dict[str, Any]) -> dict[str, Any]:
    return {
        group: {"|".join(map(str, k)) if isinstance(k, tuple) else str(k): v for k, v in rows.items()}
        for group, rows in res.items()
    }


def _params(spec: Any) -> Any:
    from cdra_gym.physics import ArmParams

    return ArmParams().replace(**spec.params)


def _design_values() -> dict[str, Any]:
    """The controller settings the prose names, read from their one home (agents.nn_mpc, ArmParams)
    when the results are measured, and stored with them."""
    from agents.nn_mpc.controller import ESTIMATOR_MARGIN, MPCConfig
    from cdra_gym.physics import ArmParams

    cfg, arm = MPCConfig(), ArmParams()
    qp_default, qp_paper = cfg.qp_settings(arm), MPCConfig(preset="paper").qp_settings(arm)
    return {
        "margin": ESTIMATOR_MARGIN,
        "cap": cfg.max_disturbance_gain,
        "fallback": cfg.fallback_error,
        "old_gain": OLD_LOOP["disturbance_gain"],
        "dt_ms": num_text(arm.control_dt * 1e3),
        "np": qp_default.prediction_horizon,
        "nc": qp_default.control_horizon,
        "n_moves": qp_default.n_moves,
        "w_y": num_text(qp_default.output_weight),
        "w_u": num_text(qp_default.input_weight),
        "w_du": num_text(qp_default.rate_weight),
        "rho": num_text(qp_default.slack_weight),
        "du_max": rad_text(qp_default.du_max),
        "y_max": num_text(qp_default.y_max),
        "u_paper": rad_text(qp_paper.u_max),
        "u_default": rad_text(qp_default.u_max),
        "rate_limit": rad_text(arm.pulley_rate_limit),
        "pulley_range": rad_text(arm.pulley_range),
        "accel": num_text(cfg.accel_bound),
        "backlash": rad_text(arm.backlash),
        "target_speed": num_text(cfg.target_speed),
    }


def _horizontal_agent(name: str) -> Any:
    import agents
    from agents.nn_mpc import NNMPCAgent

    if name == "nn-mpc (static)":
        return NNMPCAgent(preset="default", name="nn-mpc")
    if name == "mpc (chain)":
        from agents.nn_mpc import DeadbandMPCAgent
        from agents.surrogates import load_surrogate

        return DeadbandMPCAgent(surrogate=load_surrogate(kind="chain"))
    return agents.make(name)


def measure_horizontal(fig_dir: Path = FIG_DIR, steps: int | None = None) -> dict[str, Any]:
    """Closed loops in the horizontal world (gravity 0, 20 s or ``steps``, env seed 0): every
    HORIZONTAL_AGENTS on both paper tasks with the nominal plant (the three-panel figures of nn-mpc and
    ik-bc, into ``fig_dir``), then nn-mpc and ik-bc on every HORIZONTAL_CHANGES plant; rows keyed
    (change, task, agent)."""
    import warnings

    import gymnasium as gym

    from agents.figures import episode_figures
    from cdra_gym.envs.presets import env_id
    from cdra_gym.evaluation import run_episode

    rows: dict[tuple, dict[str, Any]] = {}
    for change, params in HORIZONTAL_CHANGES.items():
        names = list(HORIZONTAL_AGENTS) if change == "none" else ["nn-mpc", "ik-bc"]
        for task in PAPER_TASKS:
            for name in names:
                env = gym.make(env_id(TASKS[task].title, "Horizontal"), params=params)
                agent = _horizontal_agent(name)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # the surrogate fitted on other ArmParams: the point here
                    ep = run_episode(env, agent, seed=0, max_steps=steps)
                m = ep.metrics()
                row = {k: m[k] for k in ("mse", "rmse_mm", "max_error_mm", "ms_per_step", "ms_per_step_p99", "steps")}
                stats = getattr(agent, "stats", None)
                row["solver_failures"] = int(stats().get("solver_failures", 0)) if stats else 0
                if change == "none" and name in ("nn-mpc", "ik-bc"):
                    fig = f"{task}_horizontal_{name}"
                    episode_figures(ep, fig_dir / fig, title=f"{task}, horizontal, {name}")
                    row["figures"] = f"mpc/{fig}"
                rows[(change, task, name)] = row
                print(f"horizontal {change:18s} {task:8s} {name:16s} mse {m['mse']:.3g}", flush=True)
    return rows


def measure(fig_dir: Path, tracks: int, skip_robustness: bool, steps: int | None) -> dict[str, Any]:
    """Every closed loop of the section (figures into ``fig_dir``), keyed as results.json stores them."""
    from agents.surrogates import load_surrogate

    static = load_surrogate(None, kind="static")
    dynamic = load_surrogate(None, kind="dynamic")
    res: dict[str, Any] = {"design": _design_values(), "paper": {}, "reach": {}, "robust": {}, "track": {}}
    loop = {"fig_dir": fig_dir, "steps": steps}
    for task in PAPER_TASKS:
        res["reach"][task] = reach_needed(task)
        for plant in ("physics", "surrogate"):
            for preset in ("default", "paper"):
                fig = f"{task}_{plant}_{preset}" if preset == "default" or plant == "physics" else None
                res["paper"][(task, plant, preset, "static")] = _run(
                    task, plant, static, static, fig, preset=preset, **loop
                )
        res["paper"][(task, "physics", "default", "dynamic")] = _run(
            task, "physics", dynamic, static, preset="default", **loop
        )
    if not skip_robustness:
        for name, change in ROBUSTNESS.items():
            for upd in ("none", "rls"):
                res["robust"][(name, upd)] = _run(
                    "circle", "physics", static, static, params=change, online_update=upd, **loop
                )
        res["sweep"] = {}
        for name, change in SWEEP.items():
            for task in PAPER_TASKS:
                res["sweep"][(name, task, "nn-mpc")] = _run(task, "physics", static, static, params=change, **loop)
                res["sweep"][(name, task, "ik-pi")] = _ik_pi(task, change, steps)
                if name in OLD_LOOP_CASES:
                    res["sweep"][(name, task, "old loop")] = _run(
                        task, "physics", static, static, params=change, **OLD_LOOP, **loop
                    )
    for seed in range(tracks):
        res["track"][seed] = _run("track", "physics", static, static, seed=seed, **loop)
    res["horizontal"] = measure_horizontal(fig_dir, steps)
    return res


def publish(staged: Path, res: dict[str, Any], doc: Path) -> None:
    """Move a finished run into place beside ``doc``: the figures drawn into ``staged`` (each run's
    folder under mpc/), then mpc/results.json, then the page's section rendered from it; each file by
    os.replace from a temporary file beside it."""
    target = data_dir(doc)
    for src in sorted(f for f in staged.rglob("*") if f.is_file()):
        dest = target / src.relative_to(staged)
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
        shutil.copyfile(src, tmp)
        os.replace(tmp, dest)
    replace_text(target / RESULTS, json.dumps(_jsonable(res), indent=1) + "\n")
    replace_text(doc, page_text(target))


_positive = int_at_least(1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mpc_report", description=__doc__.split("\n")[0])
    add_page_arguments(
        ap,
        doc_help=f"the page to write (default docs/mpc.md); its data (mpc/{RESULTS}) and figures "
        "(mpc/RUN/) go to mpc/ beside it, and nowhere else",
        render_help=f"rewrite the page from mpc/{RESULTS} (and the timing) without running",
    )
    ap.add_argument("--tracks", type=_positive, default=5, help="number of random references, >= 1 (default 5)")
    ap.add_argument(
        "--steps",
        type=_positive,
        default=None,
        help="stop every closed loop after this many steps, >= 1 (a smoke run; default: the whole reference)",
    )
    ap.add_argument("--skip-robustness", action="store_true")
    ap.add_argument(
        "--only-horizontal",
        action="store_true",
        help=f"measure only the horizontal-world section and store it into mpc/{RESULTS} beside the rest",
    )
    args = ap.parse_args(argv)
    stored = data_dir(args.doc) / RESULTS
    check_doc(ap, args.doc)
    for flag in ("render_only", "only_horizontal"):
        if getattr(args, flag) and not stored.is_file():
            ap.error(f"--{flag.replace('_', '-')}: no {stored} beside --doc {args.doc} to start from")
    if args.render_only:
        replace_text(args.doc, page_text(data_dir(args.doc)))
        return 0
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="mpc_report-") as tmp:
        staged = Path(tmp)
        if args.only_horizontal:
            res = load_results(stored)
            res["horizontal"] = measure_horizontal(staged, args.steps)
        else:
            res = measure(staged, args.tracks, args.skip_robustness, args.steps)
        publish(staged, res, args.doc)
    if not args.only_horizontal:
        print(render(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
