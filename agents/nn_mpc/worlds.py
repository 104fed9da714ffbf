"""The NN-MPC of each world: the factory that picks the agent a plant needs, on every reset.

Where gravity keeps every cable loaded the end effector is a static function of the pulley angles,
and ``NNMPCAgent`` (or its adaptive form) plans on the static surrogate. Where no load takes up the
backlash the links float inside their deadbands, and ``DeadbandMPCAgent`` plans on the state-space
deadband surrogate. Which world a plant is in is decided here alone (``world_of``), from the
gravity the agent knows and the one the shipped deadband surrogate was fitted at (its ArmParams are
in its metadata); a gravity no shipped surrogate was fitted at is the static surrogate's world.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from agents.nn_mpc.deadband import DeadbandMPCAgent
from agents.surrogates import fitted_params, load_surrogate
from cdra_gym.evaluation import Agent
from cdra_gym.physics import ArmParams

WORLDS = ("static", "deadband")
"""The worlds an NN-MPC tells apart: the cables loaded by gravity, or the links floating free."""


def world_of(params: ArmParams | None, deadband_gravity: float) -> str:
    """ "deadband" for a plant of the gravity the deadband surrogate was fitted at, else "static"
    (also for an unknown plant, None)."""
    return "deadband" if params is not None and params.gravity == deadband_gravity else "static"


def configured_params(env: gym.Env) -> ArmParams | None:
    """The plant the env is configured with (``base_params``: never a randomised env's draw), or
    None for an env that does not say."""
    return getattr(env.unwrapped, "base_params", None)


class WorldMPCAgent:
    """One NN-MPC per world, picked on every reset (``world_of``) from the plant ``known`` says the
    env presents: ``static`` in the static surrogate's world, a ``DeadbandMPCAgent`` (built on first
    use, reset on that plant) where the links float. ``active`` is the agent in use; ``stats()`` is
    its.

    Args:
        static: the agent of the static surrogate's world (``NNMPCAgent`` or ``AdaptiveMPCAgent``).
        name: the agent's name in results.
        known: the plant the agent may assume for an env (default ``configured_params``).
        deadband: makes the deadband world's agent.
    """

    def __init__(
        self,
        static: Agent,
        name: str = "nn-mpc",
        known: Callable[[gym.Env], ArmParams | None] = configured_params,
        deadband: Callable[[], DeadbandMPCAgent] = DeadbandMPCAgent,
    ) -> None:
        self.name = name
        self.static = static
        self.deadband: DeadbandMPCAgent | None = None
        self._known = known
        self._make_deadband = deadband
        self._deadband_gravity = fitted_params(load_surrogate(kind="deadband")).gravity
        self.active: Any = static

    def reset(self, env: gym.Env) -> None:
        params = self._known(env)
        if world_of(params, self._deadband_gravity) == "deadband":
            if self.deadband is None:
                self.deadband = self._make_deadband()
            self.active = self.deadband
            self.deadband.reset(env, params=params)
        else:
            self.active = self.static
            self.static.reset(env)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self.active.act(obs, info)

    def stats(self) -> dict[str, Any]:
        """The active agent's figures of the episode."""
        return self.active.stats()
