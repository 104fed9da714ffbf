"""NN-MPC, the reference controller (the paper's section 2.4 and 3).

``agents.make("nn-mpc")`` gives the default: on each reset it picks the shipped surrogate fitted in
the env's world, compared by ``ArmParams.gravity`` (the surrogates store the ArmParams they were
fitted on): the deadband surrogate (fitted at ``gravity=0``) and ``DeadbandMPCAgent`` where no load
takes up the backlash, else the static surrogate and ``NNMPCAgent``'s default preset (the pulleys'
real bounds), also for a gravity no shipped surrogate was fitted at. Keyword arguments go to
``NNMPCAgent``; naming a ``surrogate`` gives that agent alone. ``agents.make("nn-mpc-paper")`` is the
paper's Table 3 preset (|u| <= pi/3). ``python -m agents.nn_mpc --help`` runs one closed loop.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from agents.nn_mpc.controller import MPCConfig, NNMPCAgent
from agents.nn_mpc.deadband import DeadbandMPCAgent
from agents.nn_mpc.predictors import AffineRLS, DynamicPredictor, StaticPredictor, make_predictor
from agents.surrogates import fitted_params, load_surrogate


class WorldMPCAgent:
    """The default NN-MPC: ``DeadbandMPCAgent`` in the world its shipped surrogate was fitted in
    (its ``ArmParams.gravity``), ``NNMPCAgent`` (default preset) everywhere else; chosen on every
    reset from the env's configured ``ArmParams``. ``active`` is the agent in use; its attributes
    (``stats()``, ``qp``, ...) are reachable through this one.
    """

    name = "nn-mpc"

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("name", "nn-mpc")
        self._route_to(NNMPCAgent(preset=kwargs.pop("preset", "default"), **kwargs))

    def _route_to(self, loaded: Any) -> None:
        """Route between ``loaded`` (the agent where gravity loads the cables) and the deadband NN-MPC."""
        self._static = loaded
        self._deadband: DeadbandMPCAgent | None = None
        self._deadband_gravity = fitted_params(load_surrogate(kind="deadband")).gravity
        self.active: Any = loaded

    def _pick(self, gravity: float | None) -> Any:
        """Make ``active`` the agent of a world of this gravity (None: unknown, the loaded one)."""
        if gravity is not None and gravity == self._deadband_gravity:
            if self._deadband is None:
                self._deadband = DeadbandMPCAgent()
            self.active = self._deadband
        else:
            self.active = self._static
        return self.active

    def reset(self, env: gym.Env) -> None:
        params = getattr(env.unwrapped, "base_params", None)
        self._pick(None if params is None else params.gravity).reset(env)

    def act(self, obs: Any, info: dict[str, Any]) -> Any:
        return self.active.act(obs, info)

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("_") or attr == "active":
            raise AttributeError(attr)
        return getattr(self.active, attr)


def make_default(**kwargs: Any) -> WorldMPCAgent | NNMPCAgent:
    """The default NN-MPC (``WorldMPCAgent``; MPCConfig fields as kwargs); with ``surrogate=`` the
    ``NNMPCAgent`` on that surrogate alone."""
    if "surrogate" in kwargs:
        kwargs.setdefault("name", "nn-mpc")
        return NNMPCAgent(preset=kwargs.pop("preset", "default"), **kwargs)
    return WorldMPCAgent(**kwargs)


def make_paper(**kwargs: Any) -> NNMPCAgent:
    """The paper's Table 3 preset: |u| <= pi/3 (ArmParams.joint_limit), everything else as make_default."""
    kwargs.setdefault("name", "nn-mpc-paper")
    return NNMPCAgent(preset="paper", **kwargs)


__all__ = [
    "AffineRLS",
    "DeadbandMPCAgent",
    "DynamicPredictor",
    "MPCConfig",
    "NNMPCAgent",
    "StaticPredictor",
    "WorldMPCAgent",
    "make_default",
    "make_paper",
    "make_predictor",
]
