"""Controllers behind one interface: ``make(name, **kwargs)`` returns an agent with
``reset(env)`` and ``act(obs, info) -> action``.

Agents are looked up lazily by entry point, so importing ``agents`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

from cdra_gym.evaluation import Agent

# name -> "module:factory"; the factory takes the keyword arguments given to make().
REGISTRY: dict[str, str] = {
    "nn-mpc": "agents.nn_mpc:make_default",
    "nn-mpc-paper": "agents.nn_mpc:make_paper",
    "nn-mpc-adaptive": "agents.nn_mpc.adaptive:make_adaptive",
    "ik-pi": "agents.classical:IKPIAgent",
    "ik-bc": "agents.classical:BacklashAgent",
    "ik-bc-accel": "agents.classical:make_ik_bc_accel",
    "ik-bc-adaptive": "agents.nn_mpc.adaptive:AdaptiveBacklashAgent",
    "hold": "agents.classical:HoldAgent",
    "ppo": "agents.rl.policy:make_ppo",
    "sac": "agents.rl.policy:make_sac",
    "td3": "agents.rl.policy:make_td3",
    "residual-sac": "agents.rl.residual:make_residual_sac",
}


def names() -> list[str]:
    """The names make() accepts."""
    return sorted(REGISTRY)


def make(name: str, **kwargs: Any) -> Agent:
    """The agent registered as ``name``; an unknown name raises ValueError listing the valid ones."""
    if name not in REGISTRY:
        raise ValueError(f"unknown agent {name!r}; valid agents: {', '.join(names())}")
    module, _, attr = REGISTRY[name].partition(":")
    factory = getattr(importlib.import_module(module), attr)
    return factory(**kwargs)


__all__ = ["REGISTRY", "Agent", "make", "names"]
