"""docs/accel_limit.md, rendered from docs/accel_limit.json alone (``python -m benchmarks.accel_limit`` measures it)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from cdra_gym.evaluation import TASK_WORLDS

HOLD_RATIO = 100.0
"""The RL track's target in every world: >= 100x below hold's MSE on every task."""


def crossing_time(backlash: float, accel_limit: float, max_speed: float) -> float:
    """Least time (s) for a pulley at rest to turn through ``backlash`` (rad) and stop, at most
    ``accel_limit`` (rad/s^2) and ``max_speed`` (rad/s): bang-bang, with a cruise where the speed
    limit is met."""
    t_peak = math.sqrt(backlash / accel_limit)  # time to the midpoint at full acceleration
    if accel_limit * t_peak <= max_speed:
        return 2 * t_peak
    t_ramp = max_speed / accel_limit
    return 2 * t_ramp + (backlash - accel_limit * t_ramp**2) / max_speed


def _cell(row: dict[str, Any] | None) -> str:
    if row is None:
        return "-"
    return f"{row['mse']:.3g} ({row['time_on_stop_s']:.1f} s)"


def render(data: dict[str, Any]) -> str:
    pr = data["protocol"]
    rows = data["rows"]
    limits = pr["limits"]
    track = pr["track_limit"]
    by = {(r["agent"], r["task"], r["accel_limit"]): r for r in rows}
    tasks = [t for t in pr["tasks"] if any(r["task"] == t for r in rows)]
    heldout = f"{len(pr['heldout_seeds'])} held-out reference(s) of {pr['heldout_duration']:g} s (seeds {pr['heldout_seeds']})"
    cap = f"; each episode cut to {pr['max_steps']} steps" if pr.get("max_steps") else ""

    def label(lim: float) -> str:
        return f"accel_limit {lim:g}" + (" (the track's)" if lim == track else "")

    out = [
        "# The acceleration mode's limit",
        "",
        f"Written by `python -m benchmarks.accel_limit` from `docs/accel_limit.json` (git {data['git_revision'][:12]}, "
        f"cdra-gym {data['cdra_gym']}).",
        "",
        "The RL track acts in the `acceleration` mode: an action a changes each pulley's speed by a * accel_limit * dt, "
        f"the speed staying within the rate limit ({pr['pulley_max_speed']:.3g} rad/s). The track's limit is the env's "
        f"default, {track:g} rad/s^2. Where a link reverses and no load keeps its cable taken up (the Horizontal world, "
        "gravity 0), its pulley has to cross the whole backlash before the cable pulls again; the least time to turn "
        f"through the paper's backlash ({pr['backlash']:.3g} rad) from rest to rest:",
        "",
        "| action mode | least time to cross the backlash (s) |",
        "|---|---|",
        f"| rate (a pulley moves at up to the rate limit at once) | {pr['backlash'] / pr['pulley_max_speed']:.3f} |",
        *(
            f"| acceleration, {label(lim)} | {crossing_time(pr['backlash'], lim, pr['pulley_max_speed']):.3f} |"
            for lim in limits
        ),
        "",
        "## ik-bc in the acceleration mode at each limit",
        "",
        "`ik-bc-accel` (the inverse kinematics behind the inverse deadband, through its braking servo: the base of "
        "`residual-sac`) is the model-based law as it acts in the acceleration mode, so its score at a limit is what "
        "that limit leaves a controller that knows the plant; a learner in the same MDP meets the same limit. Beside "
        "it, `ik-bc` and `hold` in rate mode (the leaderboard's rows). MSE in m^2 on the physics plant, the time with "
        f"a joint on its stop in brackets; the leaderboard's tasks, env seed 0, `heldout` pooled over {heldout}{cap}.",
        "",
        "| task | hold | ik-bc (rate) | " + " | ".join(f"ik-bc-accel, {label(lim)}" for lim in limits) + " |",
        "|---|---|---|" + "---|" * len(limits),
    ]
    for task in tasks:
        cells = [_cell(by.get(("hold", task, None))), _cell(by.get(("ik-bc", task, None)))]
        cells += [_cell(by.get(("ik-bc-accel", task, float(lim)))) for lim in limits]
        out.append(f"| {task} | " + " | ".join(cells) + " |")
    out += [
        "",
        f"Least limit at which ik-bc-accel is >= {HOLD_RATIO:g}x below `hold` on every task of a world (the RL "
        "track's target for its learners there):",
        "",
    ]
    worlds = dict.fromkeys(TASK_WORLDS[t][1] for t in tasks)
    for world in worlds:
        wt = [t for t in tasks if TASK_WORLDS[t][1] == world]
        ok = []
        for lim in limits:
            pairs = [(by.get(("hold", t, None)), by.get(("ik-bc-accel", t, float(lim)))) for t in wt]
            if all(h is not None and a is not None for h, a in pairs) and all(
                h["mse"] >= HOLD_RATIO * a["mse"] for h, a in pairs
            ):
                ok.append(lim)
        name = "The paper's world" if world is None else f"The {world} world"
        where = f"{name} ({', '.join(wt)})"
        if ok:
            out.append(f"- {where}: {ok[0]:g} rad/s^2" + (" (the track's)" if ok[0] == track else "") + ".")
        else:
            out.append(f"- {where}: none of those measured.")
    out.append("")
    return "\n".join(out)


def render_page(docs: Path) -> str:
    """The page from ``docs/accel_limit.json`` (``benchmarks.pages``)."""
    return render(json.loads((docs / "accel_limit.json").read_text()))
