"""The interface every controller implements (do-mpc's make_step, SB3's predict)."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np


def require_action_mode(mode: str, agent: str, supported: tuple[str, ...] = ("rate", "position")) -> str:
    """``mode`` if ``agent`` can act in it, else ValueError naming the modes it supports."""
    if mode not in supported:
        raise ValueError(f"{agent} acts in action_mode {' or '.join(map(repr, supported))}, the env has {mode!r}")
    return mode


@runtime_checkable
class Agent(Protocol):
    """A controller: ``reset(env)`` at the start of an episode (after ``env.reset``), then
    ``act(obs, info)`` every step, returning an action in ``env.action_space``.

    ``reset`` may read the unwrapped env (its params, action mode and reference) but must not step
    it. ``act`` must be deterministic given the episode so far (the leaderboard's protocol).
    """

    name: str

    def reset(self, env: gym.Env) -> None: ...

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray: ...
