"""What a surrogate costs to evaluate: microseconds per call, measured in the run that fitted it."""

from __future__ import annotations

import timeit
from typing import Any

import numpy as np


def surrogate_timing(
    static: Any, dynamic: Any, deadband: Any = None, chain: Any = None, calls: int = 1000, horizon: int = 60
) -> dict:
    """Microseconds per call of the surrogates' evaluation and Jacobians (best of 5 repeats); for
    the deadband model also a free run with its sensitivities along a ``horizon``-step horizon."""
    u = np.array([0.6, 0.5, 0.4])
    y_hist = np.tile([1.5, 0.1], (dynamic.na, 1))
    u_hist = np.tile(u, (dynamic.nb, 1))
    cases = {
        "static_predict_us": lambda: static.predict(u),
        "static_jacobian_us": lambda: static.jacobian(u),
        "dynamic_step_us": lambda: dynamic.step(y_hist, u_hist),
        "dynamic_jacobians_us": lambda: dynamic.jacobians(y_hist, u_hist),
    }
    if deadband is not None:
        x = deadband.initial_state(u - deadband.backlash / 2)
        u_seq = u + 0.05 * np.sin(np.arange(horizon) / 7.0)[:, None]
        cases["deadband_step_us"] = lambda: deadband.step(x, u)
        cases["deadband_jacobians_us"] = lambda: deadband.jacobians(x, u)
    if chain is not None:
        xc = np.concatenate([u - chain.backlash / 2, np.zeros(3)])
        cases["chain_step_us"] = lambda: chain.step(xc, u)
    out: dict = {"calls": calls}
    for name, fn in cases.items():
        out[name] = min(timeit.repeat(fn, number=calls, repeat=5)) / calls * 1e6
    if deadband is not None:
        n = max(1, calls // horizon)
        out["horizon"] = horizon
        out["deadband_horizon_linearise_us"] = (
            min(timeit.repeat(lambda: deadband.linearise(x, u_seq), number=n, repeat=5)) / n * 1e6
        )
    return out
