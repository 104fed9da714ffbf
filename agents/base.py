"""The interface every controller implements (do-mpc's make_step, SB3's predict)."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np


@runtime_checkable
class Agent(Protocol):
    """A controller: ``reset(env)`` at the start of an episode (after ``env.reset``), then
    ``act(obs, info)`` every step, returning an action in ``env.action_space``.

    ``reset`` may read the unwrapped env (its params, action mode and reference) but must not step
    it. An agent that plans pulley angles turns them into an action with the env's inverse map,
    ``env.unwrapped.action_for(pulley_angles)``, which serves every action mode. ``act`` must be deterministic given the episode so far (the leaderboard's protocol).
    """

    name: str

    def reset(self, env: gym.Env) -> None: ...

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray: ...
