"""NN-MPC results for docs/mpc.md: the paper tasks on both plants and presets, reach, robustness,
random references.

``python -m benchmarks.mpc_report`` runs every closed loop below once (deterministic: seed 0, the
shipped surrogates) and writes its section of docs/mpc.md between the ``mpc_report`` markers, with
figures in docs/mpc/. ``python -m benchmarks.mpc_speed`` writes the timing section beside it.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.mpc_speed import DOC, write_section

START, END = "<!-- mpc_report:start -->", "<!-- mpc_report:end -->"
FIG_DIR = DOC.parent / "mpc"
PAPER_MSE = {"rhombus": 1e-4, "circle": 4.99e-5}
"""The paper's section 3 (its "10e-5" for the rhombus read as 1e-4), obtained on the surrogate."""
TARGET_MSE = {"rhombus": 1e-5, "circle": 5e-6}
"""Issue targets on the physics plant, default preset."""
ROBUSTNESS = {
    "payload 0.05 kg": {"payload_mass": 0.05},
    "payload 0.1 kg": {"payload_mass": 0.1},
    "cable stiffness x0.1": {"cable_stiffness": 1e4},
    "backlash pi/4": {"backlash": math.pi / 4},
    "backlash pi/2": {"backlash": math.pi / 2},
}


def reach_needed(task: str) -> dict[str, float]:
    """Pulley angles that hold each reference point (IK within the joint limits, warm-started; the
    links hang backlash/2 below their pulleys): the largest |u| and the share of points beyond pi/3."""
    from cdra_gym.envs import references as refs
    from cdra_gym.physics import ArmParams, holding_pulley_angles, inverse_kinematics

    p = ArmParams()
    ref = refs.rhombus(p.control_dt) if task == "rhombus" else refs.circle(p.control_dt)
    q, us, missed = None, [], 0
    for r in ref[1::10]:
        try:
            q = inverse_kinematics(r, p, q0=q)
        except ValueError:
            missed += 1
            continue
        us.append(holding_pulley_angles(q, p))
    u = np.array(us)
    return {
        "max_abs_u": float(np.abs(u).max()),
        "share_beyond_pi_3": float(np.mean(np.abs(u).max(axis=1) > p.joint_limit + 1e-9)),
        "ik_missed": missed,
        "points": len(ref[1::10]),
    }


def _run(task: str, plant: str, surrogate: Any, static: Any, fig: str | None = None, **kw: Any) -> dict[str, Any]:
    from agents.nn_mpc.controller import MPCConfig
    from agents.nn_mpc.run import RunSpec, run, write_outputs

    cfg_keys = set(MPCConfig.__dataclass_fields__)
    cfg = MPCConfig(**{k: v for k, v in kw.items() if k in cfg_keys})
    spec_kw = {k: v for k, v in kw.items() if k not in cfg_keys}
    spec = RunSpec(task=task, plant=plant, config=cfg, **spec_kw)
    t0 = time.perf_counter()
    m, ep = run(spec, surrogate=surrogate, static_surrogate=static)
    m["wall_s"] = time.perf_counter() - t0
    m["share_at_u_bound"] = float(
        np.mean(np.isclose(np.abs(ep.pulley_angles[1:]).max(axis=1), cfg.qp_settings(_params(spec)).u_max, atol=1e-6))
    )
    if fig:
        write_outputs(FIG_DIR / fig, m, ep, title=fig.replace("_", ", "))
        m["figures"] = f"mpc/{fig}"
    print(f"{task:8s} {plant:9s} {kw} mse {m['mse']:.3g} max {m['max_error_mm']:.1f} mm", flush=True)
    return m


def _params(spec):
    from cdra_gym.physics import ArmParams

    return ArmParams().replace(**spec.params)


def _fmt(x: float) -> str:
    return f"{x:.2e}" if x < 0.01 else f"{x:.3g}"


def render(res: dict[str, Any]) -> str:
    L = [START, "## Results (`python -m benchmarks.mpc_report`)", ""]
    L += [
        "Every row is one deterministic closed loop (env seed 0, the shipped surrogates "
        "`agents/models/static` and `agents/models/dynamic`), 4000 steps for the paper tasks. MSE is the "
        "paper's Eq. 3 in m^2, averaged over both coordinates; errors in mm are Euclidean. ms/step is "
        "the controller's `act` time in that run (noisy: the machine's 2 cores were shared; "
        "see the speed section for the side-by-side benchmark).",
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
    L += [
        "",
        "So the paper's bound cannot hold these poses on our plant; the paper preset's rows above show what "
        "the loop does when the bound is imposed (share of steps with a pulley on the bound), and the default "
        "preset uses the pulleys' real range, +-pulley_range = +-pi.",
        "",
        "### Robustness: plants the surrogate was not fitted on (circle, default preset)",
        "",
        "| plant change | online update | MSE (m^2) | max error (mm) | solver failures |",
        "|---|---|---|---|---|",
    ]
    for (name, upd), m in res["robust"].items():
        L.append(f"| {name} | {upd} | {_fmt(m['mse'])} | {m['max_error_mm']:.1f} | {m['solver_failures']} |")
    L += [
        "",
        "`none` is the output-disturbance feedback alone; `rls` adds recursive least squares on an affine "
        "correction beside the surrogate (bias and Jacobian, forgetting 0.998).",
        "",
        "### Random references (CDRA-Track-v0, 10 s each, default preset, static surrogate)",
        "",
        "| seed | MSE (m^2) | max error (mm) | solver failures |",
        "|---|---|---|---|",
    ]
    for seed, m in res["track"].items():
        L.append(f"| {seed} | {_fmt(m['mse'])} | {m['max_error_mm']:.1f} | {m['solver_failures']} |")
    L.append(END)
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mpc_report", description=__doc__.split("\n")[0])
    ap.add_argument("--doc", type=Path, default=DOC)
    ap.add_argument("--tracks", type=int, default=5, help="number of random references")
    ap.add_argument("--skip-robustness", action="store_true")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from agents.surrogates import load_surrogate

    static = load_surrogate(None, kind="static")
    dynamic = load_surrogate(None, kind="dynamic")
    res: dict[str, Any] = {"paper": {}, "reach": {}, "robust": {}, "track": {}}
    for task in ("rhombus", "circle"):
        res["reach"][task] = reach_needed(task)
        for plant in ("physics", "surrogate"):
            for preset in ("default", "paper"):
                fig = f"{task}_{plant}_{preset}" if preset == "default" or plant == "physics" else None
                res["paper"][(task, plant, preset, "static")] = _run(task, plant, static, static, fig, preset=preset)
        res["paper"][(task, "physics", "default", "dynamic")] = _run(task, "physics", dynamic, static, preset="default")
    if not args.skip_robustness:
        for name, change in ROBUSTNESS.items():
            for upd in ("none", "rls"):
                res["robust"][(name, upd)] = _run("circle", "physics", static, static, params=change, online_update=upd)
    for seed in range(args.tracks):
        res["track"][seed] = _run("track", "physics", static, static, seed=seed)
    text = render(res)
    write_section(text, args.doc, START, END)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
