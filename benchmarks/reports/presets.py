"""docs/presets.md, rendered from docs/presets.json alone (``python -m benchmarks.presets`` measures it)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def render(data: dict) -> str:
    pr = data["protocol"]
    out = [
        "# The harder worlds, measured",
        "",
        f"Written by `python -m benchmarks.presets` from `docs/presets.json` (git {data['git_revision'][:12]}, "
        f"cdra-gym {data['cdra_gym']}). The presets' values are in `cdra_gym.envs.presets.WORLDS`.",
        "",
        "## Ringing when the pulleys stop",
        "",
        f"ik-pi drives CDRA-Rhombus-v0 (with the params shown) for {pr['move_steps']} steps along its first side, "
        f"then the pulleys are held for {pr['hold_steps']} steps. The end effector's swing about where it comes to "
        f"rest (its mean over the last 0.5 s), along the swing's main direction: the peak, the extrema beyond "
        f"{pr['ring_threshold_m'] * 1e3:g} mm counted in oscillations (two per oscillation), the last of them, "
        "the largest swing from 1 s after the stop on, and the time with any cable slack while held.",
        "",
        "| case | params | link A damping ratio | pymunk steps | peak (mm) | oscillations | last (s) | after 1 s (mm) | slack (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in data["ringing"].items():
        params = ", ".join(f"{k}={v:g}" for k, v in r["params"].items()) or "-"
        out.append(
            f"| {name} | {params} | {r['damping_ratio_link_a']:.3g} | {r['pymunk_steps']} | {r['peak_mm']:.1f} | "
            f"{r['oscillations']:g} | {r['last_extremum_s']:.2f} | {r['after_1s_mm']:.2f} | {r['time_slack_s']:.2f} |"
        )
    out += [
        "",
        "## The ik-pi baseline in each world",
        "",
        f"One episode per task (seed 0); the Randomized world over seeds {pr['randomized_seeds']}, each a different "
        "plant, mean and worst. Safety figures: the simulated time "
        + (f"(s, in the first {pr['episode_steps']} steps)" if "episode_steps" in pr else "(s, of 20)")
        + " with any joint on its stop, any cable slack, any cable at its slip tension.",
        "",
        "| world | task | episodes | RMSE (mm) | max error (mm) | on stop (s) | slack (s) | at slip (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = data["ik_pi"]
    for world, task in dict.fromkeys((r["world"], r["task"]) for r in rows):
        rs = [r for r in rows if r["world"] == world and r["task"] == task]

        def cell(key, fmt, rs=rs):
            v = [r[key] for r in rs]
            return format(v[0], fmt) if len(v) == 1 else f"{format(np.mean(v), fmt)} (worst {format(max(v), fmt)})"

        out.append(
            f"| {world} | {task} | {len(rs)} | {cell('rmse_mm', '.1f')} | {cell('max_error_mm', '.1f')} | "
            f"{cell('time_on_stop_s', '.2f')} | {cell('time_slack_s', '.2f')} | {cell('time_at_slip_s', '.2f')} |"
        )
    sp = data["speed"]
    d = sp["draws_pymunk_steps"]
    out += [
        "",
        "## Cost of the Randomized world",
        "",
        f"CDRA-Track-v0 with random actions, {pr['speed_steps']} steps per run, one run each (single runs, so noisy)"
        f". Default params: {sp['default_steps_per_s']:,.0f} steps/s. pymunk steps per control "
        f"step over {pr['draws']} resets of CDRA-Track-Randomized-v0: mean {d['mean']:.1f}, median {d['median']:g}, 90th percentile "
        f"{d['p90']:g}, max {d['max']}. At the corners of the box:",
        "",
        "| payload (kg) | stiffness (N m/rad) | damping (N m s/rad) | backlash (rad) | pymunk steps | steps/s |",
        "|---|---|---|---|---|---|",
    ]
    for c in sp["corners"]:
        p = c["params"]
        out.append(
            f"| {p['payload_mass']:g} | {p['cable_stiffness']:g} | {p['cable_damping']:g} | {p['backlash']:.3g} | "
            f"{c['pymunk_steps']} | {c['steps_per_s']:,.0f} |"
        )
    return "\n".join(out) + "\n"


def render_page(docs: Path) -> str:
    """docs/presets.md from docs/presets.json alone."""
    return render(json.loads((docs / "presets.json").read_text()))
