"""The leaderboard's record, ``leaderboard.json``: the keys of its rows, its per-cell aggregates,
and what makes a stored record valid.

``benchmarks.leaderboard_runner.report`` writes the record, ``benchmarks.leaderboard_publish``
copies it into docs/ and ``benchmarks.submit`` merges an outside agent's rows into the published
one; each reads a stored record through ``read_board``, which names what is wrong with it.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from benchmarks.aggregate import summarize
from benchmarks.jobs import metrics_fault, number_fault
from cdra_gym.evaluation import METRIC_KEYS

ROW_KEYS = ("action_mode", *METRIC_KEYS, "training_steps", "training_wall_time_s")
"""The keys of a row: the protocol's metrics (``cdra_gym.evaluation.METRIC_KEYS``), the action mode
and the policy's training."""


def aggregate_cells(rows: list[dict]) -> list[dict[str, Any]]:
    """Per (agent, task): the MSE over its seeds summarised (``benchmarks.aggregate.summarize``:
    mean, std, rliable's IQM and interval; None where a single score has no interval)."""
    by_cell: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in rows:
        by_cell[(r["agent"], r["task"])].append(r["mse"])
    cells = []
    for (agent, task), scores in by_cell.items():
        s = summarize(scores)
        summary = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in vars(s).items()}
        cells.append({"agent": agent, "task": task, "metric": "mse", **summary})
    return cells


_BOARD_LISTS = ("rows", "cells", "skipped", "failed")
_META_TYPES: dict[str, tuple[type, ...]] = {
    "budget": (str,),
    "seeds": (int,),
    "agents": (list,),
    "tasks": (list,),
    "wall_time_s": (int, float),
    "date": (str,),
    "git_revision": (str,),
    "train_steps": (dict,),
    "heldout_seeds": (list,),
    "heldout_duration": (int, float),
}
"""The meta keys of a leaderboard record that its page and --resume read, and their JSON types."""


def board_fault(data: Any) -> str | None:
    """What is wrong with a leaderboard record (leaderboard.json as ``report`` writes it), None if
    nothing: its lists, the meta its page reads, every row (a valid eval result's metrics)."""
    if not isinstance(data, dict):
        return f"a JSON {type(data).__name__}, not a leaderboard record"
    for key in _BOARD_LISTS:
        if not isinstance(data.get(key), list) or not all(isinstance(x, dict) for x in data[key]):
            return f"{key!r} is not a list of records"
    meta = data.get("meta")
    if not isinstance(meta, dict):
        return "no 'meta' record"
    for key, types in _META_TYPES.items():
        if not isinstance(meta.get(key), types) or isinstance(meta[key], bool):
            return f"meta {key} is {meta.get(key)!r}"
    for key in ("agents", "tasks"):
        if not all(isinstance(x, str) for x in meta[key]):
            return f"meta {key} is {meta[key]!r}, not a list of names"
    if number_fault(meta["wall_time_s"]):
        return f"meta wall_time_s is {number_fault(meta['wall_time_s'])}"
    figs = data.get("figures")
    if not (
        isinstance(figs, dict) and isinstance(figs.get("episodes"), list) and isinstance(figs.get("overlays"), dict)
    ):
        return "no 'figures' record"
    for i, row in enumerate(data["rows"]):
        fault = metrics_fault(row, "eval")
        if fault is None and not (isinstance(row.get("agent"), str) and isinstance(row.get("task"), str)):
            fault = "no agent or task"
        if fault is None and number_fault(row.get("seed"), integer=True):
            fault = f"seed is {number_fault(row.get('seed'), integer=True)}"
        if fault:
            return f"row {i} ({row.get('agent')} on {row.get('task')}): {fault}"
    return None


def read_board(path: Path) -> tuple[dict | None, str | None]:
    """(the leaderboard record in ``path``, None), or (None, what is wrong with it, naming ``path``)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return None, f"{path}: unreadable ({type(exc).__name__}: {exc})"
    fault = board_fault(data)
    return (None, f"{path}: {fault}") if fault else (data, None)
