"""The ``randomize`` argument of the CDRA envs: per-reset ranges of ArmParams fields, checked at
construction (every corner of the box must be a plant the numerics hold) and drawn on each reset
from the env's ``np_random``."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import numpy as np

from cdra_gym.physics import ArmParams

__all__ = ["NOT_RANDOMIZABLE", "RANDOMIZE_SCALES", "box_corners", "check_randomize", "draw"]

RANDOMIZE_SCALES = ("uniform", "log")
"""How a ``randomize`` range is drawn: (low, high) or (low, high, "uniform") uniformly, and
(low, high, "log") log-uniformly (uniform in log(value); low > 0), for a field spanning decades."""


NOT_RANDOMIZABLE = {
    "control_dt": "it sets the reference's sampling and the episode length; make one env per control step",
    "substeps": "it is an integer setting of the numerics, not a physical parameter",
    "solver_iterations": "it is an integer setting of the numerics, not a physical parameter",
}


def draw(randomize: Mapping[str, tuple[float, float, str]], rng: np.random.Generator) -> dict[str, float]:
    """One draw of each randomised field, in the order of ``randomize`` (one generator call each)."""
    out = {}
    for name, (lo, hi, scale) in randomize.items():
        if scale == "log":
            # clipped: exp(log(x)) may round just past the range it was checked at
            out[name] = min(max(math.exp(rng.uniform(math.log(lo), math.log(hi))), lo), hi)
        else:
            out[name] = float(rng.uniform(lo, hi))
    return out


def check_randomize(
    randomize: Mapping[str, tuple[float, float]] | None, params: ArmParams
) -> dict[str, tuple[float, float, str]]:
    """The ``randomize`` argument checked against ``params`` and normalised to (low, high, scale) per
    field; ValueError naming the field for a bad range, a field that cannot be drawn, or a corner
    of the box the numerics cannot hold."""
    if randomize is None:
        return {}
    if not isinstance(randomize, Mapping):
        raise ValueError(
            f"randomize must be a dict of ArmParams field -> (low, high), got {type(randomize).__name__} {randomize!r}"
        )
    out = {}
    for name, bounds in randomize.items():
        if name in NOT_RANDOMIZABLE:
            raise ValueError(f"randomize[{name!r}]: {name} cannot be randomised: {NOT_RANDOMIZABLE[name]}")
        bounds = tuple(bounds) if isinstance(bounds, (tuple, list)) else bounds
        scale = "uniform"
        if isinstance(bounds, tuple) and len(bounds) == 3:
            bounds, scale = bounds[:2], bounds[2]
            if scale not in RANDOMIZE_SCALES:
                raise ValueError(
                    f"randomize[{name!r}]: the third entry must be one of {RANDOMIZE_SCALES}, got {scale!r}"
                )
        try:
            lo, hi = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise ValueError(
                f"randomize[{name!r}] must be a (low, high) pair or a (low, high, 'log') triple, got {bounds!r}"
            ) from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(f"randomize[{name!r}] must be finite with low <= high, got {bounds!r}")
        if scale == "log" and lo <= 0:
            raise ValueError(f"randomize[{name!r}]: a log-uniform range needs low > 0, got {bounds!r}")
        params.replace(**{name: lo})  # unknown field or invalid value -> ValueError naming it
        params.replace(**{name: hi})
        out[name] = (lo, hi, scale)
    # every corner of the box must be a plant the numerics can hold (the pymunk steps a cable needs
    # rise with stiffness and payload and fall with damping, so the corners bound the box)
    for draw in box_corners(params, out):
        draw.pymunk_steps  # noqa: B018 -- raises ValueError for a cable the numerics cannot hold
    return out


def box_corners(params: ArmParams, box: Mapping[str, tuple]) -> list[ArmParams]:
    """The plants at the corners of a randomisation box, (low, high[, scale]) per field (just
    ``params`` without one)."""
    corners = itertools.product(*((b[0], b[1]) for b in box.values()))
    return [params.replace(**dict(zip(box, c, strict=True))) for c in corners]
