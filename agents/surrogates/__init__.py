"""Neural surrogates of the plant, as the NN-MPC uses them (the paper's section 2.3).

Signals, at the 5 ms control step (``ArmParams.control_dt``):

* ``u`` (3,): the pulley angles C, B, A in rad *after* a control step, i.e. the commanded angles
  after the plant's range and rate limits (``ArmState.pulley_angles``);
* ``y`` (2,): the end-effector x, y in m at the same instant (``ArmState.ee_pos``).

``StaticSurrogate`` is the paper's net, y = f(u): 3 -> H tanh -> 2 with MATLAB ``mapminmax``
scaling of inputs and outputs inside. ``DynamicSurrogate`` is a NARX model built around a static
net, y_{k+1} = s(u_{k+1}) + g(r_k, ..., r_{k-na+1}, u_{k+1}, du_{k+1}, ..., du_{k-nb+3}), with
r_j = y_j - s(u_j) the static net's residual and du_j = u_j - u_{j-1}; ``u_hist[-1]`` is the pulley
angle at the same instant as the predicted output (the command of the step being predicted).
``DeadbandSurrogate`` is a state-space model of the links inside their deadbands (absolute link
angles and speeds, the play operator of the backlash and a tanh net for the free links), for worlds
where the end effector is no function of the pulley angles; ``ChainSurrogate`` (``chain.py``) is
the arm's rigid-chain equations of motion behind the same deadbands, with identified inertia,
payload and friction ratios. docs/sysid.md explains the choices and gives the measured errors.

Models are stored as a torch ``state_dict`` (``.pt``) plus JSON metadata beside it (``.json``:
architecture, scalings, the ArmParams they were fitted on, signal definitions, metrics and the
SHA-256 of the ``.pt``); ``load_surrogate`` checks both.

The rooms: ``scaling`` (``MapMinMax``), ``nets`` (``TanhNet``), ``models`` (the static and the
dynamic surrogate), ``deadband`` and ``chain`` (the state-space ones, on ``link_state``), ``files``
(the file format: ``save_surrogate``, ``load_surrogate``). This package re-exports their public names.
"""

from __future__ import annotations

from agents.surrogates.chain import ChainSurrogate
from agents.surrogates.deadband import DeadbandSurrogate
from agents.surrogates.files import (
    DEFAULT_FILES,
    FORMAT,
    MODELS_DIR,
    SIGNALS,
    Surrogate,
    check_params,
    fitted_params,
    load_surrogate,
    save_surrogate,
)
from agents.surrogates.link_state import LinkState
from agents.surrogates.models import DynamicSurrogate, StaticSurrogate
from agents.surrogates.nets import TanhNet
from agents.surrogates.scaling import MapMinMax

__all__ = [
    "DEFAULT_FILES",
    "FORMAT",
    "MODELS_DIR",
    "SIGNALS",
    "ChainSurrogate",
    "DeadbandSurrogate",
    "DynamicSurrogate",
    "LinkState",
    "MapMinMax",
    "StaticSurrogate",
    "Surrogate",
    "TanhNet",
    "check_params",
    "fitted_params",
    "load_surrogate",
    "save_surrogate",
]
