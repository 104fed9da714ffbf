"""docs/accel_limit.md, rendered from docs/accel_limit.json and the stored validation rows (``python -m benchmarks.accel_limit`` measures the first)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from benchmarks.reports.leaderboard import HOLD_RATIO_TARGET as HOLD_RATIO
from cdra_gym.evaluation import TASK_WORLDS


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


def render_learners(rows: list[dict[str, Any]], track: float) -> list[str]:
    """The validation rows (``agents.rl.validate``'s) of every training env on which some run was
    trained at another limit than the track's: the runs at each limit side by side, the rest of
    their setting alike (algorithm, training env and steps, hyperparameters, validation set)."""

    def limit(r: dict[str, Any]) -> float:
        return float(r["training_env_kwargs"].get("accel_limit", track))

    def setting(r: dict[str, Any]) -> str:
        kw = {k: v for k, v in r["training_env_kwargs"].items() if k != "accel_limit"}
        return json.dumps(
            [r["algo"], r["training_env_id"], r["training_steps"], kw, r["training_hyperparams"], r["env_id"],
             r.get("family") or "random", r.get("amplitude"), r["episodes"], r["duration"]],
            sort_keys=True,
        )  # fmt: skip

    varied = {setting(r) for r in rows if limit(r) != track}
    groups: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in rows:
        if setting(r) in varied:
            groups.setdefault((setting(r), limit(r)), []).append(r)
    if not groups:
        return []
    out = [
        "",
        "## Learners trained at other limits",
        "",
        "Runs of `agents.rl.train` whose recipe differs from the track's in `accel_limit` alone, each scored by "
        "`python -m agents.rl.validate` on validation references of its training env (env seeds from 2001: never a "
        "training draw, a held-out reference or a paper task; the rows of "
        "[rl_track_tuning.md](rl_track_tuning.md#validation-of-the-recipes)). Mean MSE over the training seeds "
        "(m^2), each seed's, and the mean time with a joint on its stop per reference.",
        "",
        "| algorithm | training env, steps | validation | accel_limit | n seeds | mean MSE | seeds: MSE | on stop (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (_, lim), rs in sorted(groups.items()):
        r0 = rs[0]
        fam = "shapes" if (r0.get("family") or "random") == "shapes" else f"random, amplitude {r0.get('amplitude')}"
        rs = sorted(rs, key=lambda r: (r.get("training_seed") is None, r.get("training_seed")))
        mses = [r["mse"] for r in rs]
        seeds = ", ".join(f"{r.get('training_seed')}: {r['mse']:.2g}" for r in rs)
        on_stop = sum(r["time_on_stop_s"] for r in rs) / len(rs)
        mark = " (the track's)" if lim == track else ""
        out.append(
            f"| {r0['algo']} | {r0['training_env_id']}, {r0['training_steps']:,} | {r0['env_id']}, {fam}, "
            f"{r0['episodes']} x {r0['duration']:g} s | {lim:g}{mark} | "
            f"{len(rs)} | {sum(mses) / len(mses):.2g} | {seeds} | {on_stop:.1f} |"
        )
    out.append("")
    return out


def render_page(docs: Path) -> str:
    """The page from ``docs/accel_limit.json`` and the validation rows of
    ``docs/rl_track_tuning/validation.jsonl`` (``benchmarks.pages``)."""
    data = json.loads((docs / "accel_limit.json").read_text())
    text = render(data)
    path = docs / "rl_track_tuning" / "validation.jsonl"
    if path.is_file():
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        text = text.rstrip("\n") + "\n" + "\n".join(render_learners(rows, data["protocol"]["track_limit"]))
    return text
