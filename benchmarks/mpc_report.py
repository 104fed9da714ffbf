"""NN-MPC results for docs/mpc.md: the paper tasks on both plants and presets, reach, robustness,
random references.

``python -m benchmarks.mpc_report`` runs every closed loop below once (deterministic: seed 0, the
shipped surrogates) and stores its data (results.json) and figures in docs/mpc/; ``python -m
benchmarks.mpc_speed`` stores the timing beside them (speed.json). Each then writes docs/mpc.md whole,
rendered from the data stored there (``page_text``): this section between the ``mpc_report``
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

from benchmarks.mpc_speed import DOC, data_dir
from benchmarks.pages import replace_text
from cdra_gym.paper import TASKS as PAPER_TASKS
from cdra_gym.paper import TRACKING_MSE as PAPER_MSE

START, END = "<!-- mpc_report:start -->", "<!-- mpc_report:end -->"
FIG_DIR = data_dir(DOC)
"""The published data and figures of docs/mpc.md."""
RESULTS = "results.json"
TARGET_MSE = {"rhombus": 1e-5, "circle": 5e-6}

HORIZONTAL_TARGET = 1e-4
"""The horizontal world's target per paper task, m^2: the paper's figure, now where the backlash is exposed."""
HORIZONTAL_STRETCH = 1e-5
"""Its stretch goal, m^2."""
HORIZONTAL_STEP_MS = (5.0, 10.0)
"""Controller time per step in the horizontal world: median and p99 budget, ms (the 5 ms sample time)."""
HORIZONTAL_AGENTS = {
    "nn-mpc": "DeadbandMPCAgent, the default there",
    "ik-bc": "ik-pi's inverse kinematics behind the inverse deadband",
    "ik-pi": "inverse kinematics, backlash taken up as under gravity",
    "nn-mpc (static)": "NNMPCAgent on the static surrogate, the default before",
    "mpc (chain)": "DeadbandMPCAgent on the rigid-chain surrogate, the best free run of docs/sysid.md",
}
"""The controllers compared in the horizontal world, with what each is."""
HORIZONTAL_CHANGES = {
    "none": {},
    "payload 0.5 kg": {"payload_mass": 0.5},
    "backlash 0.5 rad": {"backlash": 0.5},
    "backlash 1.4 rad": {"backlash": 1.4},
    "cable k 1e3, c 10": {"cable_stiffness": 1e3, "cable_damping": 10.0},
    "joint damping x10": {"joint_damping": 0.02},
}
"""Horizontal-world plants the deadband surrogate was not fitted on (the nominal's fields changed)."""
"""Issue targets on the physics plant, default preset."""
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


def sweep_target(ik_pi_mse: float) -> float:
    """The robustness target: MSE no worse than the better of 1e-4 m^2 and twice ik-pi's."""
    return max(1e-4, 2.0 * ik_pi_mse)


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
    from cdra_gym.envs import references as refs
    from cdra_gym.physics import ArmParams, path_holding_angles

    p = ArmParams()
    ref = refs.rhombus(p.control_dt) if task == "rhombus" else refs.circle(p.control_dt)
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


def _fmt(x: float) -> str:
    return f"{x:.2e}" if x < 0.01 else f"{x:.3g}"


DESIGN = """# NN-MPC, the reference controller

Generated by `python -m benchmarks.mpc_report` (results) and `python -m benchmarks.mpc_speed` (timing);
do not edit by hand. One closed loop: `python -m agents.nn_mpc --task {rhombus,circle,track} --out DIR`
(`--preset {default,paper}`, `--plant {physics,surrogate}`, `--surrogate PATH`, `--online-update rls`,
`--param NAME=VALUE`), writing `DIR/metrics.json` and the three figures.

## What it does each {dt_ms} ms step

1. Reads the measured end effector y_t and pulley angles u_t from `info`, and the next Np = {np}
   reference points from the env (`reference_window`).
2. Evaluates the surrogate at u_t (static: y = f(u), the paper's 3-20-2 tanh net; dynamic: the NARX
   model of `agents.surrogates`) with its analytic Jacobian, and updates the output-disturbance
   estimate d <- d + g (y_t - model(u_t) - d), started at the first measurement (offset-free feedback),
   with the gain g set by the plant's cables (below).
3. Builds the QP of Eq. (2) with Table 3's settings around u_t: Np {np}, Nc {nc}, weights {w_y} / {w_u} / {w_du},
   |du| <= {du_max} per step, soft |y| <= {y_max} m (one slack, weight {rho}), and |u| <= {u_paper} (paper preset)
   or |u| <= {u_default} (default preset). `agents/nn_mpc/qp.py` holds it twice: in cvxpy, built once with
   Parameters (DPP, asserted), and condensed by hand ({n_moves} moves + 1 slack) for DAQP, the default; a test
   checks that both give the same first move within 1e-5 rad.
4. Applies the first move as the action the env's inverse map gives (`env.unwrapped.action_for(u_t + du)`;
   rate mode: du / ({rate_limit}); position mode: (u_t + du) / {pulley_range}; acceleration mode, which needs the env's
   `accel_limit` at least the QP's {accel} rad/s^2 bound: the change of pulley speed). A failed
   solve repeats the last applied move (the shifted previous plan after it) and is counted (`solver_failures`).

## What the physics plant asked for beyond Table 3 (default preset)

Table 3 was tuned on the network as the plant. On the physics plant a cable acts only at the edges of its {backlash}
deadband, with stiff dampers, and the tasks touch the joint stops; the default preset therefore adds:

- **Input target from the inverted reference** (`input_target="reference"`): the input weight pulls
  towards the surrogate inverted along the previewed reference (Gauss-Newton, warm-started, with the
  joints kept mid-range in the Jacobian's null space, at most {target_speed} rad/s). The arm starts stretched, a
  kinematic singularity where bending has no first-order effect: linearised at u_t alone the
  controller rotated the straight arm, accumulated x error, then jumped and lost the arm (seen with
  the nominal kinematics as the model, during development).
- **Disturbance gain from the cables** instead of a deadbeat 1: g = {margin} * 2 * `slow_cable_rate` * dt,
  at most {cap} (`MPCConfig.estimator_gain`; on a randomised env, the slowest corner of its box). The
  estimator closes a loop around a surrogate that has no cable dynamics, so it must stay slower than
  the slowest cable mode settles; the robustness sweep below shows the former fixed {old_gain} diverging.
- **The surrogate shifted to the plant's ArmParams** (`params_shift`): where the env's (nominal)
  ArmParams differ from those the surrogate was fitted on, the model is evaluated at u minus
  `holding_offset`, the change of the pulley angles that hold the measured pose (the backlash taken up
  against gravity, the cables' stretch under their load). Without it a changed backlash, or a soft
  cable with a payload, leaves an offset along the path that only the slow estimator removes.
- **Safeguard** (`fallback_error`, {fallback} m): past that measured error the ik-pi law takes the arm from
  the measured pose for the rest of the episode, its moves held to the same rate, input and
  acceleration bounds. It is a net for plants the surrogate does not fit at all, not a tracking law.
- **Pulley acceleration bound, {accel} rad/s^2, on the applied move** (|du_1 - du_0| <= {accel} dt^2): without
  it, the pulley-speed jump of the rhombus' first moves spiked the cable tensions and threw the arm off
  its cables; bounding the whole plan's move changes instead distorted the first move.
- **Joint bounds**: the joints (differences of neighbouring pulley angles while the cables are loaded)
  within +-joint_limit, so that the pulleys do not wind past a link held by its stop; both paper
  tasks need a joint at its stop.

The paper preset keeps Table 3's input bound (|u| <= joint_limit = {u_paper}) and the same additions, so
that the two presets differ by the bound alone.
"""


def _rad(x: float) -> str:
    """An angle as the paper writes it, a fraction of pi where it is one (pi/16, pi/3, pi)."""
    for d in range(1, 65):
        n = round(x * d / math.pi)
        if n and math.isclose(x, n * math.pi / d, rel_tol=1e-12):
            g = math.gcd(n, d)
            n, d = n // g, d // g
            return ("pi" if n == 1 else f"{n}pi") + ("" if d == 1 else f"/{d}")
    return f"{x:.4g}"


def _num(x: float) -> str:
    """A setting as the prose writes it: 20, 1.6, 1e-4, 1e5."""
    if float(x).is_integer() and abs(x) < 1000:
        return str(int(x))
    if 0.01 <= abs(x) < 1000:
        return f"{x:g}"
    mantissa, exponent = f"{x:.2e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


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
        "dt_ms": _num(arm.control_dt * 1e3),
        "np": qp_default.prediction_horizon,
        "nc": qp_default.control_horizon,
        "n_moves": qp_default.n_moves,
        "w_y": _num(qp_default.output_weight),
        "w_u": _num(qp_default.input_weight),
        "w_du": _num(qp_default.rate_weight),
        "rho": _num(qp_default.slack_weight),
        "du_max": _rad(qp_default.du_max),
        "y_max": _num(qp_default.y_max),
        "u_paper": _rad(qp_paper.u_max),
        "u_default": _rad(qp_default.u_max),
        "rate_limit": _rad(arm.pulley_rate_limit),
        "pulley_range": _rad(arm.pulley_range),
        "accel": _num(cfg.accel_bound),
        "backlash": _rad(arm.backlash),
        "target_speed": _num(cfg.target_speed),
    }


STEP_BUDGET_MS = 1.0
"""The controller's time budget per step (median), ms."""


def _meets(rows: dict[tuple, dict[str, Any]], surrogate: str) -> bool | None:
    """Whether the runs with this surrogate on the physics plant (default preset) meet TARGET_MSE on
    every paper task (None if one is missing)."""
    runs = [rows.get((task, "physics", "default", surrogate)) for task in TARGET_MSE]
    if not all(runs):
        return None
    return all(m["mse"] <= TARGET_MSE[task] for task, m in zip(TARGET_MSE, runs, strict=True))


def _static_vs_dynamic(rows: dict[tuple, dict[str, Any]]) -> str:
    """The comparison of the two surrogates, each verdict read from the runs."""
    st, dy = _meets(rows, "static"), _meets(rows, "dynamic")
    if st is None or dy is None:
        return ""
    verdict = {True: "meets", False: "misses"}
    dyn_ms = max(m["step_ms_median"] for k, m in rows.items() if k[1:] == ("physics", "default", "dynamic"))
    over = "more" if dyn_ms > STEP_BUDGET_MS else "less"
    both = (
        f"both {'meet' if st else 'miss'} the tracking targets"
        if st == dy
        else (f"the static surrogate {verdict[st]} the tracking targets, the dynamic one {verdict[dy]} them")
    )
    return (
        f" The default agent uses the static one: {both}, and the dynamic model's linearisation (NARX Jacobians "
        f"and its free response over 60 steps) costs {over} than the {STEP_BUDGET_MS:g} ms budget (up to "
        f"{dyn_ms:.2f} ms/step median here)."
    )


def _online_update(robust: dict[tuple, dict[str, Any]], paper: dict[tuple, dict[str, Any]]) -> str:
    """What the runs say of the online update, and what the default runs used."""
    none = {n: m for (n, u), m in robust.items() if u == "none"}
    if not none:
        return ""
    worst_name, worst = max(none.items(), key=lambda kv: kv[1]["mse"])
    target = TARGET_MSE["circle"]
    within = "within" if worst["mse"] <= target else "beyond"
    defaults = {m["config"]["online_update"] for m in paper.values() if m.get("config", {}).get("preset") == "default"}
    default = f" The default runs above used `online_update={defaults.pop()!r}`." if len(defaults) == 1 else ""
    return (
        f"Without the update the worst of these plants ({worst_name}) tracks at {_fmt(worst['mse'])} m^2, {within} "
        f"the circle's target {_fmt(target)} (the largest disturbance estimate in these runs was "
        f"{max(m['max_disturbance_m'] for m in none.values()) * 1e3:.0f} mm: a changed backlash moves every link "
        f"against its pulley).{default}"
    )


def _length(rows: Any, dt_ms: float | None = None) -> str:
    """How long the closed loops of ``rows`` ran, as the page says it: "4000 steps", or with the step
    ``dt_ms`` "20 s" (a range where they differ)."""
    steps = sorted({m["steps"] for m in rows})
    if not steps:
        return "no"
    if dt_ms is None:
        ends, unit = [str(n) for n in (steps[0], steps[-1])], "steps"
    else:
        ends, unit = [f"{n * dt_ms / 1e3:g}" for n in (steps[0], steps[-1])], "s"
    return f"{ends[0] if ends[0] == ends[1] else '-'.join(ends)} {unit}"


def render(res: dict[str, Any]) -> str:
    """The mpc_report section of docs/mpc.md, from the results alone (docs/mpc/results.json)."""
    dt_ms = float(res["design"]["dt_ms"])
    design = DESIGN
    for key, value in res["design"].items():  # not str.format: the prose has {a,b} choices in it
        design = design.replace("{" + key + "}", str(value))
    L = [START, design, "## Results (`python -m benchmarks.mpc_report`)", ""]
    L += [
        "Every row is one deterministic closed loop (env seed 0, the shipped surrogates "
        f"`agents/surrogates/models/static` and `agents/surrogates/models/dynamic`), {_length(res['paper'].values())} "
        "for the paper tasks. MSE is the paper's Eq. 3 in m^2, averaged over both coordinates; errors in mm are Euclidean. ms/step is "
        "the controller's `act` time in that run (a single run, so noisy; see the speed section for the "
        "side-by-side benchmark).",
        "",
        "### Paper tasks",
        "",
        "| task | plant | preset | surrogate | MSE (m^2) | paper | target | max error (mm) | max abs u (rad) | "
        "steps at u bound | solver failures | ms/step median |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, m in res["paper"].items():
        task, plant, preset, sur = key
        target = _fmt(TARGET_MSE[task]) if (plant == "physics" and preset == "default") else ""
        ok = ""
        if target:
            ok = " (met)" if m["mse"] <= TARGET_MSE[task] else " (**missed**)"
        paper = _fmt(PAPER_MSE[task]) if plant == "surrogate" else ""
        L.append(
            f"| {task} | {plant} | {preset} | {sur} | {_fmt(m['mse'])}{ok} | {paper} | {target} | "
            f"{m['max_error_mm']:.1f} | {m['max_abs_pulley_rad']:.3f} | {100 * m['share_at_u_bound']:.1f} % | "
            f"{m['solver_failures']} | {m['step_ms_median']:.2f} |"
        )
    L += [
        "",
        "The paper's column is its section 3, obtained with the network as the plant (its rhombus figure, printed "
        "'10e-5', is read as 1e-4); the surrogate-plant rows are the like-for-like comparison.",
    ]
    cmp = []
    for task in ("rhombus", "circle"):
        st, dy = (
            res["paper"].get((task, "physics", "default", "static")),
            res["paper"].get((task, "physics", "default", "dynamic")),
        )
        if st and dy:
            cmp.append(
                f"{task}: static {_fmt(st['mse'])} at {st['step_ms_median']:.2f} ms/step, dynamic {_fmt(dy['mse'])} "
                f"at {dy['step_ms_median']:.2f} ms/step"
            )
    L += [
        "",
        "Static against dynamic surrogate on the physics plant (default preset): "
        + "; ".join(cmp)
        + "."
        + _static_vs_dynamic(res["paper"]),
    ]
    L += ["", "Figures (trajectory as the paper's Figs. 9/12, x/y error as Figs. 10/13, pulleys as Figs. 11/14):", ""]
    for key, m in res["paper"].items():
        if "figures" in m:
            d = m["figures"]
            L.append(f"- {', '.join(key)}: ![]({d}/trajectory.png) ![]({d}/error.png) ![]({d}/pulleys.png)")
    L += ["", "### Does |u| <= pi/3 reach the tasks?", ""]
    L += [
        "Pulley angles that hold each reference point (every 10th), from the inverse kinematics within the "
        "joint limits (warm-started along the path) and `holding_pulley_angles` (with gravity each link hangs "
        "backlash/2 = pi/6 below its pulley):",
        "",
        "| task | largest abs u needed (rad) | points needing abs u > pi/3 | IK misses |",
        "|---|---|---|---|",
    ]
    for task, r in res["reach"].items():
        L.append(
            f"| {task} | {r['max_abs_u']:.3f} (pi/3 = {math.pi / 3:.3f}) | {100 * r['share_beyond_pi_3']:.0f} % "
            f"of {r['points']} | {r['ik_missed']} |"
        )
    beyond = any(r["share_beyond_pi_3"] > 0 for r in res["reach"].values())
    L += [
        "",
        (
            "So the paper's bound cannot hold these poses on our plant"
            if beyond
            else "The paper's bound holds these poses"
        )
        + "; the paper preset's rows above show what the loop does when the bound is imposed (share of steps with a "
        "pulley on the bound), and the default preset uses the pulleys' real range, +-pulley_range = +-pi.",
        "",
        "### Robustness: plants the surrogate was not fitted on (circle, default preset)",
        "",
        "| plant change | online update | MSE (m^2) | max error (mm) | solver failures |",
        "|---|---|---|---|---|",
    ]
    for (name, upd), m in res["robust"].items():
        L.append(f"| {name} | {upd} | {_fmt(m['mse'])} | {m['max_error_mm']:.1f} | {m['solver_failures']} |")
    better = [n for (n, u), m in res["robust"].items() if u == "rls" and m["mse"] < res["robust"][(n, "none")]["mse"]]
    worse = [n for (n, u), m in res["robust"].items() if u == "rls" and m["mse"] >= res["robust"][(n, "none")]["mse"]]
    L += [
        "",
        "`none` is the output-disturbance feedback alone; `rls` adds recursive least squares on an affine "
        "correction beside the surrogate (bias and Jacobian, forgetting 0.998). "
        f"The update lowered the MSE for: {', '.join(better) or 'none'}; it raised it for: {', '.join(worse) or 'none'}. "
        + _online_update(res["robust"], res["paper"]),
        "",
        *_render_sweep(res.get("sweep", {}), res["design"]),
        *_render_horizontal(res.get("horizontal", {}), dt_ms),
        f"### Random references (CDRA-Track-v0, {_length(res['track'].values(), dt_ms)} each, default preset, "
        "static surrogate)",
        "",
        "| seed | MSE (m^2) | max error (mm) | solver failures |",
        "|---|---|---|---|",
    ]
    for seed, m in res["track"].items():
        L.append(f"| {seed} | {_fmt(m['mse'])} | {m['max_error_mm']:.1f} | {m['solver_failures']} |")
    L.append(END)
    return "\n".join(L) + "\n"


def _render_sweep(sweep: dict[tuple, dict[str, Any]], design: dict[str, Any]) -> list[str]:
    if not sweep:
        return []
    L = [
        "### Robustness sweep: the default agent beside ik-pi on changed plants (both paper tasks)",
        "",
        "Target: MSE no worse than the better of 1e-4 m^2 and twice ik-pi's on the same task. The agent reads the "
        "env's ArmParams only for its bounds, its estimator gain and the surrogate's shift (`params_shift`); the "
        "surrogate's weights stay those fitted on the paper's plant. `safeguard` is the step at which the ik-pi law took over (`fallback_error`), if it did. "
        "`growth` is the RMS error over the last quarter of the episode over that of the second quarter (nn-mpc, "
        "then ik-pi): above 1 the error grew.",
        "",
        "| plant change | task | estimator gain | nn-mpc MSE | ik-pi MSE | target | verdict | nn-mpc max error (mm) | "
        "safeguard | growth |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    worst = None
    for (name, task, agent), m in sweep.items():
        if agent != "nn-mpc":
            continue
        ik = sweep[(name, task, "ik-pi")]["mse"]
        target = sweep_target(ik)
        ok = m["mse"] <= target
        if worst is None or m["mse"] / target > worst[0]:
            worst = (m["mse"] / target, name, task, m["mse"], ik)
        fb = "-" if m.get("fallback_step") is None else f"step {m['fallback_step']}"
        growth = f"{m['error_growth']:.2g} / {sweep[(name, task, 'ik-pi')]['error_growth']:.2g}"
        L.append(
            f"| {name} | {task} | {m['disturbance_gain']:.4f} | {_fmt(m['mse'])} | {_fmt(ik)} | {_fmt(target)} | "
            f"{'met' if ok else '**missed**'} | {m['max_error_mm']:.1f} | {fb} | {growth} |"
        )
    L += [
        "",
        f"Worst case against its target: {worst[1]}, {worst[2]}: nn-mpc {_fmt(worst[3])} beside ik-pi "
        f"{_fmt(worst[4])} ({worst[0]:.2g} x the target).",
        "",
    ]
    old = [(k, m) for k, m in sweep.items() if k[2] == "old loop"]
    if old:
        L += [
            "**Why it diverged on the softer cable.** The output-disturbance estimator closes a feedback loop "
            "around the surrogate, a static map with no cable dynamics: whatever the measurement does that the "
            "map does not predict, the estimator feeds back, and the QP cancels it with the pulleys. On a soft "
            "cable the arm rings in a lightly damped mode; an estimator faster than that mode settles "
            "(`ArmParams.slow_cable_rate`) feeds the ringing back in phase and the oscillation grows. The same loop "
            f"with the former fixed gain {design['old_gain']} and no safeguard:",
            "",
            "| plant change | task | MSE (m^2) | max error (mm) |",
            "|---|---|---|---|",
        ]
        for (name, task, _), m in old:
            L.append(f"| {name} | {task} | {_fmt(m['mse'])} | {m['max_error_mm']:.1f} |")
        L += [
            "",
            "On the stiff, heavily damped cable the former gain failed otherwise: at the rhombus vertex (1.2, 0), "
            "where every joint sits on its stop, the fast estimator wound the pulleys against the stopped links "
            "and the arm fell off its cables (the rhombus row above; the circle has no such vertex). "
            f"The default gain is therefore {design['margin']} of twice that rate per step, capped at "
            f"{design['cap']} (`MPCConfig.estimator_gain`), and a safeguard hands the arm to the ik-pi law "
            f"if the error still passes {design['fallback']} m.",
            "",
        ]
    return L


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
        for task in ("rhombus", "circle"):
            for name in names:
                env = gym.make(env_id(task.capitalize(), "Horizontal"), params=params)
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


def _render_horizontal(rows: dict[tuple, dict[str, Any]], dt_ms: float) -> list[str]:
    if not rows:
        return []
    target, stretch = _fmt(HORIZONTAL_TARGET), _fmt(HORIZONTAL_STRETCH)
    med_ms, p99_ms = HORIZONTAL_STEP_MS
    L = [
        "### The horizontal world (gravity 0): NN-MPC on the deadband surrogate",
        "",
        f"`CDRA-Rhombus-Horizontal-v0` and `CDRA-Circle-Horizontal-v0`, {_length(rows.values(), dt_ms)} on the "
        "physics plant, env seed 0. "
        'With no load the links float inside their deadbands, so `agents.make("nn-mpc")` runs '
        "`DeadbandMPCAgent` here (the shipped `deadband-horizontal` surrogate, fitted at gravity 0; see "
        "docs/sysid.md): the inverse deadband's plan on the surrogate, linearised along the horizon, and a QP "
        f"on the deviation from it (see `agents/nn_mpc/deadband.py`). Target {target} m^2 per task (stretch "
        f"{stretch}), median time per step <= {med_ms:g} ms and p99 <= {p99_ms:g} ms (`act`, as the leaderboard "
        "times it). The agents:",
        "",
    ]
    L += [f"- `{name}`: {what}" for name, what in HORIZONTAL_AGENTS.items()]
    L += [
        "",
        "| task | agent | MSE (m^2) | RMS error (mm) | max error (mm) | ms/step median | p99 | solver failures |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (change, task, name), m in rows.items():
        if change != "none":
            continue
        mark = ""
        if name == "nn-mpc":
            mark = " (met)" if m["mse"] <= HORIZONTAL_TARGET else " (**missed**)"
        L.append(
            f"| {task} | {name} | {_fmt(m['mse'])}{mark} | {m['rmse_mm']:.2f} | {m['max_error_mm']:.1f} | "
            f"{m['ms_per_step']:.2f} | {m['ms_per_step_p99']:.2f} | {m['solver_failures']} |"
        )
    mpc = [m for (c, _, n), m in rows.items() if c == "none" and n == "nn-mpc"]
    bc = {t: m for (c, t, n), m in rows.items() if c == "none" and n == "ik-bc"}
    if mpc:
        meets = all(m["mse"] <= HORIZONTAL_TARGET for m in mpc)
        fast = all(m["ms_per_step"] <= med_ms and m["ms_per_step_p99"] <= p99_ms for m in mpc)
        cmp = ", ".join(
            f"{t} {_fmt(m['mse'])} against ik-bc's {_fmt(bc[t]['mse'])}"
            for (c, t, n), m in rows.items()
            if c == "none" and n == "nn-mpc" and t in bc
        )
        L += [
            "",
            f"nn-mpc {'meets' if meets else 'misses'} the {target} target on both tasks and "
            f"{'keeps within' if fast else 'exceeds'} the time budget; against the compensating baseline: {cmp}.",
        ]
    chain = {t: m for (c, t, n), m in rows.items() if c == "none" and n == "mpc (chain)"}
    own = {t: m for (c, t, n), m in rows.items() if c == "none" and n == "nn-mpc"}
    if chain and own:
        slow = any(m["ms_per_step"] > med_ms for m in chain.values())
        better = all(chain[t]["mse"] < own[t]["mse"] for t in chain if t in own)
        verdict = (
            f"its step exceeds the {med_ms:g} ms budget (its Jacobians take a batch of 19 chain steps at every step "
            "of the horizon), so the default stays on the deadband surrogate"
            if slow
            else "it tracks no better, so the default stays on the deadband surrogate"
            if not better
            else "it tracks better within the budget"
        )
        L += [
            "",
            "`mpc (chain)` is the same controller on the rigid-chain surrogate, whose free run is the best of "
            "docs/sysid.md: "
            + ", ".join(
                f"{t} {_fmt(m['mse'])} at {m['ms_per_step']:.2f} ms per step (median) against nn-mpc's "
                f"{_fmt(own[t]['mse'])} at {own[t]['ms_per_step']:.2f} ms"
                for t, m in chain.items()
                if t in own
            )
            + f"; {verdict}.",
        ]
    L += ["", "Plants the surrogate was not fitted on (the nominal horizontal world with one field changed):", ""]
    L += ["| plant change | task | nn-mpc MSE | ik-bc MSE | nn-mpc max error (mm) | ik-bc max error (mm) |"]
    L += ["|---|---|---|---|---|---|"]
    for change in dict.fromkeys(c for c, _, _ in rows):
        for task in ("rhombus", "circle"):
            a, b = rows.get((change, task, "nn-mpc")), rows.get((change, task, "ik-bc"))
            if a and b:
                L.append(
                    f"| {change} | {task} | {_fmt(a['mse'])} | {_fmt(b['mse'])} | {a['max_error_mm']:.1f} | "
                    f"{b['max_error_mm']:.1f} |"
                )
    L += ["", "Figures (trajectory, x/y error, pulleys, as the paper's Figs. 9-14):", ""]
    for (_, task, name), m in rows.items():
        if "figures" in m:
            d = m["figures"]
            L.append(f"- {task}, {name}: ![]({d}/trajectory.png) ![]({d}/error.png) ![]({d}/pulleys.png)")
    L.append("")
    return L


def load_results(path: Path) -> dict[str, Any]:
    """docs/mpc/results.json with its "a|b|c" keys back as tuples."""
    raw = json.loads(path.read_text())
    return {g: {tuple(k.split("|")) if "|" in k else k: v for k, v in rows.items()} for g, rows in raw.items()}


def render_page(docs: Path) -> str:
    """docs/mpc.md whole: this section from docs/mpc/results.json, then the speed section from
    docs/mpc/speed.json (FileNotFoundError if either is absent)."""
    from benchmarks import mpc_speed

    data = docs / "mpc"
    for name in (RESULTS, mpc_speed.DATA_NAME):
        if not (data / name).is_file():
            raise FileNotFoundError(f"{data / name} does not exist: docs/mpc.md is rendered from it")
    return page_text(data)


ADAPTIVE_FIGURE = Path("adaptive") / "estimates.png"
"""The adaptive NN-MPC's estimate figure (benchmarks.mpc_adaptive), inside the data folder."""
ADAPTIVE_RESULTS = "corners*.json"
"""The results the figure is drawn from (beside it): where they are stored, the page shows the figure."""


def page_text(data: Path) -> str:
    """The page from the data the folder ``data`` holds: this section from results.json, then the speed
    section from speed.json (either alone where the other has not been measured there yet). Both
    commands write the whole page so, whichever runs first into a new folder."""
    from benchmarks import mpc_speed

    sections = []
    if (data / RESULTS).is_file():
        sections.append(render(load_results(data / RESULTS)))
    if (data / mpc_speed.DATA_NAME).is_file():
        sections.append(mpc_speed.render(json.loads((data / mpc_speed.DATA_NAME).read_text())))
    if any((data / ADAPTIVE_FIGURE.parent).glob(ADAPTIVE_RESULTS)):
        sections.append(
            "## The Randomized world: the adaptive NN-MPC\n\n"
            "Where every reset draws a payload, a cable stiffness and damping and a backlash, `nn-mpc-adaptive` learns "
            "them online from the measured angles (`agents.nn_mpc.estimator`) and shifts the surrogate by the estimate; "
            "its results against the targets, the alternatives tried and the other worlds are on "
            "[mpc_adaptive.md](mpc_adaptive.md) (`python -m benchmarks.mpc_adaptive`). The estimates' error over time "
            "at the corners of the box:\n\n"
            f"![the estimates' error over time]({data.name}/{ADAPTIVE_FIGURE.as_posix()})"
        )
    return "\n\n".join(text.rstrip("\n") for text in sections) + "\n"


def measure(fig_dir: Path, tracks: int, skip_robustness: bool, steps: int | None) -> dict[str, Any]:
    """Every closed loop of the section (figures into ``fig_dir``), keyed as results.json stores them."""
    from agents.surrogates import load_surrogate

    static = load_surrogate(None, kind="static")
    dynamic = load_surrogate(None, kind="dynamic")
    res: dict[str, Any] = {"design": _design_values(), "paper": {}, "reach": {}, "robust": {}, "track": {}}
    loop = {"fig_dir": fig_dir, "steps": steps}
    for task in ("rhombus", "circle"):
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
            for task in ("rhombus", "circle"):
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


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mpc_report", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--doc",
        type=Path,
        default=DOC,
        help=f"the page to write (default docs/mpc.md); its data (mpc/{RESULTS}) and figures "
        "(mpc/RUN/) go to mpc/ beside it, and nowhere else",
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
    ap.add_argument(
        "--render-only",
        action="store_true",
        help=f"rewrite the page from mpc/{RESULTS} (and the timing) without running",
    )
    args = ap.parse_args(argv)
    stored = data_dir(args.doc) / RESULTS
    if args.doc.is_dir():
        ap.error(f"--doc {args.doc} is a directory: name the page to write (e.g. {args.doc / 'mpc.md'})")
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
