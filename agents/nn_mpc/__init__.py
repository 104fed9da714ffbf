"""NN-MPC, the reference controller (the paper's section 2.4 and 3).

The agent is an assembly of parts (``NNMPCAgent``'s docstring): a predictor
(``agents.nn_mpc.predictors``), the output-disturbance estimator (``disturbance``), an input target
(``target``), the QP (``qp``) and a safeguard (``safeguard``); ``agents.nn_mpc.worlds`` picks the
agent a world needs on every reset.

``agents.make("nn-mpc")`` gives the default: in the world the shipped deadband surrogate was fitted
in (``ArmParams.gravity`` 0, where no load takes up the backlash) ``DeadbandMPCAgent``, everywhere
else ``NNMPCAgent``'s default preset on the static surrogate (the pulleys' real bounds), also for a
gravity no shipped surrogate was fitted at. Keyword arguments go to ``NNMPCAgent``; naming a
``surrogate`` gives that agent alone. ``agents.make("nn-mpc-paper")`` is the paper's Table 3 preset
(|u| <= pi/3). ``python -m agents.nn_mpc --help`` runs one closed loop.
"""

from __future__ import annotations

from typing import Any

from agents.nn_mpc.controller import MPCConfig, NNMPCAgent
from agents.nn_mpc.deadband import DeadbandMPCAgent
from agents.nn_mpc.predictors import AffineRLS, DynamicPredictor, Predictor, StaticPredictor, make_predictor
from agents.nn_mpc.worlds import WorldMPCAgent, world_of


def make_default(**kwargs: Any) -> WorldMPCAgent | NNMPCAgent:
    """The default NN-MPC (``WorldMPCAgent`` over ``NNMPCAgent``'s default preset; MPCConfig fields as
    kwargs); with ``surrogate=`` the ``NNMPCAgent`` on that surrogate alone."""
    kwargs.setdefault("name", "nn-mpc")
    agent = NNMPCAgent(preset=kwargs.pop("preset", "default"), **kwargs)
    return agent if "surrogate" in kwargs else WorldMPCAgent(agent, name="nn-mpc")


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
    "Predictor",
    "StaticPredictor",
    "WorldMPCAgent",
    "make_default",
    "make_paper",
    "make_predictor",
    "world_of",
]
