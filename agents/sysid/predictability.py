"""How far ahead the plant itself can be predicted from its inputs: the bound on any free run.

A free run predicts a whole record from its initial state and its inputs alone, so any model's error
there is at least what the plant's own replay makes of a small error. ``plant_sensitivity`` replays
each record's recorded pulley angles on a fresh plant (``ArmSim``, the same parameters, the same rest
state) with Gaussian noise of standard deviation eps added to every input, and scores the replay
against the record as a free run is scored. eps = 0 must reproduce the record exactly (the plant is
deterministic); where a small eps already moves the end effector by centimetres, the plant's
trajectory depends on its inputs more finely than any fitted model can know them, and no model,
the plant's own equations included, can free-run through it. ``horizon_curve`` then scores a
dynamic surrogate's free run from the measured state over growing horizons, beside the static map.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.sysid.deadband import StateRecord, horizon_metrics
from agents.sysid.metrics import fit_metrics
from cdra_gym.physics import ArmParams, ArmSim

NOISE_LEVELS = (0.0, 1e-6, 1e-4, 1e-3)
"""Input noise (rad, standard deviation per pulley and step) of the plant's replays."""

DEPARTURES = (1e-3, 1e-2, 1e-1)
"""End-effector departures (m) whose first crossing times are reported."""

CURVE_EVERY = 10
"""The mean departure along the records is stored every this many steps."""

HORIZONS = (20, 50, 100, 200, 400)
"""Free-run horizons (steps from the measured state) of ``horizon_curve``."""


def replay(params: ArmParams, u: np.ndarray, eps: float, rng: np.random.Generator) -> np.ndarray:
    """The end effector (T, 2) of a fresh plant driven from rest by the pulley angles u (T, 3)
    plus Gaussian noise of standard deviation eps (rad) on every input."""
    sim = ArmSim(params)
    out = np.empty((len(u), 2))
    for k, uk in enumerate(u):
        out[k] = sim.step(uk + eps * rng.standard_normal(3) if eps > 0 else uk).ee_pos
    return out


def plant_sensitivity(
    params: ArmParams,
    records: Sequence[tuple[np.ndarray, np.ndarray]],
    test: Sequence[int],
    noise: Sequence[float] = NOISE_LEVELS,
    seed: int = 0,
) -> dict[str, Any]:
    """The plant's replays of ``records`` ((u, y) with sample 0 the rest state, as
    ``Dataset.records``) at each input noise level.

    For each eps: the free-run metrics of the replays of the records ``test`` (the held-out ones,
    scored as a surrogate's free run is), and over all records the time (s) at which the replay
    first departs from the record by each of ``DEPARTURES`` (inf where it never does), per record
    and the median, and the mean departure along the records (m) at steps CURVE_EVERY, 2 CURVE_EVERY, ...
    """
    if not records:
        raise ValueError("plant_sensitivity needs at least one record")
    if any(not 0 <= r < len(records) for r in test):
        raise ValueError(f"test records must index the {len(records)} records, got {list(test)}")
    dt = params.control_dt
    out: dict[str, Any] = {"departures_m": list(DEPARTURES), "curve_every": CURVE_EVERY, "levels": []}
    for i, eps in enumerate(noise):
        if not (np.isfinite(eps) and eps >= 0):
            raise ValueError(f"noise levels must be finite and >= 0, got {eps!r}")
        rng = np.random.default_rng([seed, i])
        pos = [replay(params, u[1:], float(eps), rng) for u, _ in records]
        dist = [np.linalg.norm(p - y[1:], axis=1) for p, (_, y) in zip(pos, records, strict=True)]
        times = {
            f"{d:g}": [float(np.argmax(e > d) + 1) * dt if np.any(e > d) else float("inf") for e in dist]
            for d in DEPARTURES
        }
        shortest = min(len(e) for e in dist)
        level: dict[str, Any] = {
            "eps": float(eps),
            "time_to_departure_s": times,
            "median_time_to_departure_s": {d: float(np.median(t)) for d, t in times.items()},
            "mean_departure_m": np.mean(np.vstack([e[:shortest] for e in dist]), axis=0)[
                CURVE_EVERY - 1 :: CURVE_EVERY
            ].tolist(),
        }
        if test:
            level["test"] = fit_metrics(np.vstack([pos[r] for r in test]), np.vstack([records[r][1][1:] for r in test]))
        out["levels"].append(level)
    return out


def horizon_curve(
    model: Any, static: Any, records: list[StateRecord], horizons: Sequence[int] = HORIZONS, stride: int = 10
) -> list[dict[str, Any]]:
    """``horizon_metrics`` at each horizon that fits in the records: the dynamic model's free run
    from the measured state over that many steps, beside the static map on the same samples."""
    shortest = min(len(r[0]) for r in records)
    return [horizon_metrics(model, static, records, int(h), stride) for h in horizons if h + 1 < shortest]
