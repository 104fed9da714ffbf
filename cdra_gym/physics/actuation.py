"""What an action does to the pulleys: the one definition the envs, the plants and the agents share.

An action is a vector in [-1, 1]^3, one entry per pulley (C, B, A). ``pulley_targets`` turns it
into pulley targets in one of ``ACTION_MODES``; ``realised_pulley_angles`` is the pulley servo:
the target clipped to +-pulley_range, reached at most pulley_rate_limit per control step (Table 1
and Table 3). ``action_for`` inverts the pair: the action whose realised pulley angles come
closest to desired ones.

>>> import numpy as np
>>> p = ArmParams()
>>> u, speed = np.zeros(3), np.zeros(3)
>>> target = pulley_targets(np.array([1.0, -0.5, 0.0]), "rate", u, speed, p)
>>> (realised_pulley_angles(target, u, p) / p.pulley_rate_limit).tolist()
[1.0, -0.5, 0.0]
>>> action_for(realised_pulley_angles(target, u, p), "rate", u, speed, p).tolist()
[1.0, -0.5, 0.0]
"""

from __future__ import annotations

import numba
import numpy as np

from cdra_gym.physics import _jitcache
from cdra_gym.physics.params import ArmParams

ACTION_MODES = ("rate", "position", "acceleration")
"""The meanings an action can have (see ``pulley_targets``)."""

DEFAULT_ACCEL_LIMIT = 20.0
"""Pulley acceleration (rad/s^2) at a_i = 1 in "acceleration" mode: the NN-MPC's bound (docs/mpc.md)."""


def check_action_mode(mode: str) -> str:
    """``mode`` if it is one of ACTION_MODES, else ValueError listing them."""
    if mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {mode!r}")
    return mode


def pulley_move(pulley_targets: np.ndarray, pulley_angles: np.ndarray, params: ArmParams) -> np.ndarray:
    """How far (rad) each pulley moves in one control step towards its target: the target is clipped
    to +-pulley_range and the move to +-pulley_rate_limit. The single clipping rule of the plant.

    >>> p = ArmParams()
    >>> round(p.pulley_rate_limit, 4), round(p.pulley_range, 4)
    (0.1963, 3.1416)
    >>> pulley_move(np.array([10.0, -10.0, 0.1]), np.array([0.0, -3.1, 0.0]), p).round(4).tolist()
    [0.1963, -0.0416, 0.1]
    """
    target = np.clip(np.asarray(pulley_targets, dtype=float), -params.pulley_range, params.pulley_range)
    return np.clip(target - pulley_angles, -params.pulley_rate_limit, params.pulley_rate_limit)


def realised_pulley_angles(pulley_targets: np.ndarray, pulley_angles: np.ndarray, params: ArmParams) -> np.ndarray:
    """The pulley angles (rad) after one control step from ``pulley_angles`` towards
    ``pulley_targets``: ``pulley_angles + pulley_move(...)``."""
    current = np.asarray(pulley_angles, dtype=float)
    return current + pulley_move(pulley_targets, current, params)


@numba.njit(cache=True)
def target_of(a: float, mode: int, u: float, w: float, rate: float, rng: float, dt: float, accel: float) -> float:
    """One pulley's target (rad) for an action entry a already clipped to [-1, 1], in mode
    ``ACTION_MODES[mode]``, from its angle u and speed w (``pulley_targets`` for one pulley; the
    compiled envs call it). rate = pulley_rate_limit, rng = pulley_range, dt = control_dt."""
    if mode == 0:
        return u + a * rate
    if mode == 2:
        vmax = rate / dt
        speed = w + a * accel * dt
        speed = -vmax if speed < -vmax else (vmax if speed > vmax else speed)
        return u + speed * dt
    return a * rng


@numba.njit(cache=True)
def _targets(a, mode, u, w, rate, rng, dt, accel, out):
    for i in range(a.shape[0]):
        x = a[i]
        x = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
        out[i] = target_of(x, mode, u[i], w[i], rate, rng, dt, accel)


def pulley_targets(
    action: np.ndarray,
    mode: str,
    pulley_angles: np.ndarray,
    pulley_speed: np.ndarray,
    params: ArmParams,
    accel_limit: float = DEFAULT_ACCEL_LIMIT,
) -> np.ndarray:
    """The pulley targets (rad) an action commands, before the plant's clipping.

    The action is clipped to [-1, 1] first. With u the pulley angles, w their speed over the last
    step (rad/s) and dt = control_dt:

    | mode | target |
    |---|---|
    | ``"rate"`` | u + a * pulley_rate_limit |
    | ``"position"`` | a * pulley_range |
    | ``"acceleration"`` | u + clip(w + a * accel_limit * dt, +-pulley_max_speed) * dt |

    >>> p = ArmParams()
    >>> pulley_targets(np.array([2.0, 0.5, -1.0]), "position", np.zeros(3), np.zeros(3), p).round(4).tolist()
    [3.1416, 1.5708, -3.1416]
    >>> pulley_targets(np.ones(3), "acceleration", np.zeros(3), np.zeros(3), p, accel_limit=20.0).tolist()
    [0.0005, 0.0005, 0.0005]
    """
    check_action_mode(mode)
    a, u, w = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (action, pulley_angles, pulley_speed)))
    out = np.empty(a.shape)
    _targets(
        a.ravel(),
        ACTION_MODES.index(mode),
        u.ravel(),
        w.ravel(),
        float(params.pulley_rate_limit),
        float(params.pulley_range),
        float(params.control_dt),
        float(accel_limit),
        out.reshape(-1),
    )
    return out


def action_for(
    desired: np.ndarray,
    mode: str,
    pulley_angles: np.ndarray,
    pulley_speed: np.ndarray,
    params: ArmParams,
    accel_limit: float = DEFAULT_ACCEL_LIMIT,
) -> np.ndarray:
    """The action in [-1, 1]^3 that brings the pulleys closest to ``desired`` (rad) in one step.

    The inverse of ``pulley_targets``, clipped to [-1, 1]: each pulley's realised angle is the
    desired one where the mode can reach it in one step, else the nearest reachable. In
    "acceleration" mode this is a one-step (deadbeat) inverse: it does not brake ahead of time,
    so a far target is overshot; plan moves within accel_limit to avoid that.

    >>> p = ArmParams()
    >>> u = np.array([0.0, 1.0, -1.0])
    >>> action_for(u + np.array([0.1, -1.0, 0.0]), "rate", u, np.zeros(3), p).round(4).tolist()
    [0.5093, -1.0, 0.0]
    >>> action_for(np.array([0.0, 1.0, 4.0]), "position", u, np.zeros(3), p).round(4).tolist()
    [0.0, 0.3183, 1.0]
    """
    check_action_mode(mode)
    want = np.asarray(desired, dtype=float)
    u = np.asarray(pulley_angles, dtype=float)
    if mode == "rate":
        a = (want - u) / params.pulley_rate_limit
    elif mode == "acceleration":
        dt = params.control_dt
        a = ((want - u) / dt - np.asarray(pulley_speed, dtype=float)) / (accel_limit * dt)
    else:
        a = want / params.pulley_range
    return np.clip(a, -1.0, 1.0)


_jitcache.refresh(__name__)  # a cache compiled from other kernel sources is flushed (see _jitcache)
