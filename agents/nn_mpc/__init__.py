"""NN-MPC, the reference controller (the paper's section 2.4 and 3).

``agents.make("nn-mpc")`` gives the default preset (the pulleys' real bounds), ``agents.make("nn-mpc-paper")``
the paper's Table 3 preset (|u| <= pi/3). ``python -m agents.nn_mpc --help`` runs one closed loop.
"""

from __future__ import annotations

from typing import Any

from agents.nn_mpc.controller import MPCConfig, NNMPCAgent
from agents.nn_mpc.predictors import AffineRLS, DynamicPredictor, StaticPredictor, make_predictor


def make_default(**kwargs: Any) -> NNMPCAgent:
    """The default NN-MPC: Table 3's horizons and weights, |u| <= pulley_range (MPCConfig fields as kwargs)."""
    kwargs.setdefault("name", "nn-mpc")
    return NNMPCAgent(preset=kwargs.pop("preset", "default"), **kwargs)


def make_paper(**kwargs: Any) -> NNMPCAgent:
    """The paper's Table 3 preset: |u| <= pi/3 (ArmParams.joint_limit), everything else as make_default."""
    kwargs.setdefault("name", "nn-mpc-paper")
    return NNMPCAgent(preset="paper", **kwargs)


__all__ = [
    "AffineRLS",
    "DynamicPredictor",
    "MPCConfig",
    "NNMPCAgent",
    "StaticPredictor",
    "make_default",
    "make_paper",
    "make_predictor",
]
