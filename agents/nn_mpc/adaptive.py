"""NN-MPC and ik-bc that learn the plant they are on (the Randomized world).

A real arm's controller knows its geometry, its limits and gravity, not the payload it carries or
how its cables have worn. The agents here read from the env only that (``known_params``: every
ArmParams field except ``ESTIMATED_FIELDS``, and the randomisation box, the env's public
configuration) and learn the rest with ``CableEstimator`` from the measured pulley, link and joint
angles while they track.

``AdaptiveMPCAgent`` is ``NNMPCAgent`` (the static surrogate fitted on the paper's plant, default
preset) with its input shift (``params_shift``, docs/mpc.md) taken from the estimate: the model is
evaluated at u minus the difference between the take-up the estimated plant needs to hold the
measured pose (each cable's half backlash plus its stretch under the estimated load) and the
take-up of the plant the surrogate was fitted on. ``shift`` picks the mechanism:

* ``"estimate"`` (default): from the estimated parameters, a smooth function of the pose;
* ``"measured"``: from the measured deflection itself (no parameters: the take-up now, with every
  transient of the cables in it);
* ``"none"``: no shift (the nominal NN-MPC, but blind to the env's parameters).

The disturbance estimator's gain follows the estimated cable (``MPCConfig.estimator_gain`` of the
estimate, never above the slowest corner of a randomisation box when the env has one). The
joint bound's rest pose moves with the shift. The safeguard hands the arm to the adaptive ik-bc.

``AdaptiveBacklashAgent`` is ik-bc (``BacklashAgent``) on the same estimates: the inverse deadband
takes each cable's take-up from the estimator instead of its own running measurement.

Where gravity is 0 (the Horizontal world) no load takes up the backlash; ``make_adaptive`` then
runs the deadband NN-MPC, as ``nn-mpc`` does.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np

from agents.classical import BacklashAgent
from agents.nn_mpc.controller import KnownPlant, NNMPCAgent
from agents.nn_mpc.estimator import ESTIMATED_FIELDS, CableEstimator, EstimatorConfig
from agents.nn_mpc.safeguard import Safeguard
from agents.nn_mpc.worlds import WorldMPCAgent
from agents.surrogates import fitted_params
from cdra_gym.envs.randomize import box_corners
from cdra_gym.physics import ArmParams, gravity_torques, holding_pulley_angles

SHIFTS = ("estimate", "measured", "none")
GAIN_EVERY = 100
"""Steps between recomputations of the disturbance gain from the estimate (8 ms each)."""


# ----------------------------------------------------------------------------- what the agent knows
def known_params(env: gym.Env, prior: dict[str, float] | None = None) -> ArmParams:
    """The plant an adaptive agent may assume at reset: the env's configured ArmParams for every
    field it does not estimate (geometry, limits, gravity, control step), read field by field from
    ``base_params``; for each estimated field (``ESTIMATED_FIELDS``), ``prior`` if it names it, else
    the centre of the env's randomisation box where the env draws it (the geometric centre of a log
    range: the configured value of a drawn field is never read), else the env's configured value
    (a world's preset, such as SoftCable's cable, is the plant's public description, not a draw).
    Never the env's drawn ``params``."""
    base = env.unwrapped
    configured = base.base_params
    known = {
        f.name: getattr(configured, f.name) for f in dataclasses.fields(ArmParams) if f.name not in ESTIMATED_FIELDS
    }
    box = getattr(base, "randomize", None) or {}
    for name in ESTIMATED_FIELDS:
        if prior and name in prior:
            known[name] = float(prior[name])
        elif name in box:
            lo, hi, *scale = box[name]
            known[name] = math.sqrt(lo * hi) if scale and scale[0] == "log" and lo > 0 else 0.5 * (lo + hi)
        else:
            known[name] = getattr(configured, name)
    return ArmParams(**known)


def fitted_take_up(q: np.ndarray, fitted: ArmParams) -> np.ndarray:
    """Signed take-up u - phi (rad) that holds the joints ``q`` on the plant a surrogate was fitted
    on (``holding_offset``'s convention: the loaded side's half backlash plus the stretch)."""
    tau = gravity_torques(q, fitted)
    side = np.where(tau > 0, -1.0, 1.0)
    return side * (fitted.backlash / 2 + np.minimum(np.abs(tau), fitted.cable_max_torque) / fitted.cable_stiffness)


def _sides(q: np.ndarray) -> np.ndarray:
    return np.where(np.cos(np.cumsum(q)) >= 0, 1.0, -1.0)


# ----------------------------------------------------------------------------- NN-MPC
class AdaptiveMPCAgent(NNMPCAgent):
    """NN-MPC with online identification of the cables and the payload (module docstring): the
    NN-MPC's parts on ``known_params``, with its input shift and disturbance gain from the estimate
    and the adaptive ik-bc behind its safeguard.

    Args:
        shift: "estimate", "measured" or "none" (module docstring).
        prior: prior values of ``ESTIMATED_FIELDS`` (default: ``known_params``'s).
        estimator: ``EstimatorConfig``.
        adapt_gain: recompute the disturbance gain from the estimate every ``GAIN_EVERY`` steps.
        **overrides: ``MPCConfig`` fields (as ``NNMPCAgent``).
    """

    def __init__(
        self,
        shift: str = "estimate",
        prior: dict[str, float] | None = None,
        estimator: EstimatorConfig | None = None,
        adapt_gain: bool = True,
        name: str = "nn-mpc-adaptive",
        **overrides: Any,
    ) -> None:
        if shift not in SHIFTS:
            raise ValueError(f"shift must be one of {SHIFTS}, got {shift!r}")
        super().__init__(name=name, **overrides)
        self.shift_mode = shift
        self.prior = dict(prior or {})
        self.estimator_config = estimator or EstimatorConfig()
        self.adapt_gain = bool(adapt_gain)
        self.estimator: CableEstimator | None = None

    def known_plant(self, env: gym.Env) -> KnownPlant:
        """``known_params`` (never the env's drawn params), and the corners of the env's box around them."""
        assumed = known_params(env, self.prior)
        return KnownPlant(params=assumed, nominal=assumed, corners=box_corners(assumed, env.unwrapped.randomize))

    def reset(self, env: gym.Env) -> None:
        """Assemble the NN-MPC on ``known_params``, start the estimator (shared with the safeguard's ik-bc)."""
        self.estimator = None
        super().reset(env)
        assumed = self.assumed = self.params
        self._fitted_surrogate = fitted_params(self.surrogate) or assumed
        self.estimator = CableEstimator(assumed, self.estimator_config)
        if self.safeguard is not None:
            self.safeguard.backup.share(self.estimator)  # one estimate for both laws
        box = env.unwrapped.randomize
        self._gain_cap = self.config.estimator_gain(box_corners(assumed, box)) if box else None
        self._steps = 0
        self._u_rest_fitted = holding_pulley_angles(np.zeros(3), self._fitted_surrogate)
        self._estimate_log: list[dict[str, Any]] = []

    def _make_safeguard(self, env: gym.Env) -> Safeguard | None:
        """The hand-over to the adaptive ik-bc past ``fallback_error``: its own moves, no take-over."""
        if self.config.fallback_error is None:
            return None
        guard = Safeguard(
            self.config.fallback_error,
            AdaptiveBacklashAgent(prior=self.prior, estimator=self.estimator_config),
            take_over=False,
            bounded=False,
        )
        guard.reset(env)
        return guard

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Update the estimate (and from it the gain and the rest pose), then the NN-MPC's move
        (after the safeguard tripped, adaptive ik-bc's)."""
        if self.estimator is None:
            raise RuntimeError("call reset(env) before act()")
        est = self.estimator.update(info)
        self._estimate_log.append(est.to_dict())
        if self.adapt_gain and self._steps % GAIN_EVERY == 0:
            # the damping shows in the deflection only while a link rings; until it does (0), the prior's
            plant = est.params(self.assumed)
            if est.cable_damping <= 0:
                plant = plant.replace(cable_damping=self.assumed.cable_damping)
            gain = self.config.estimator_gain(plant)
            self.disturbance.gain = gain if self._gain_cap is None else min(gain, self._gain_cap)
        self._steps += 1
        if self._started:
            self._u_rest = self._u_rest_fitted + self._shift_at(np.zeros(3))
        return super().act(obs, info)

    def _shift(self, info: dict[str, Any]) -> np.ndarray:
        q = np.asarray(info.get("joint_angles", np.full(3, np.nan)), float)
        if self.shift_mode == "none" or not np.all(np.isfinite(q)):
            return np.zeros(3)
        if self.shift_mode == "measured":
            u = np.asarray(info["pulley_angles"], float)
            return (u - np.cumsum(q)) - fitted_take_up(q, self._fitted_surrogate)
        return self._shift_at(q)

    def _shift_at(self, q: np.ndarray) -> np.ndarray:
        if self.shift_mode != "estimate" or self.estimator is None:
            return np.zeros(3)
        return _sides(q) * self.estimator.stretch(q) - fitted_take_up(q, self._fitted_surrogate)

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["estimate"] = self.estimator.estimate.to_dict() if self.estimator is not None else None
        out["shift"] = self.shift_mode
        return out

    @property
    def estimate_history(self) -> list[dict[str, Any]]:
        """The estimate after each step of the episode (``Estimate.to_dict``)."""
        return list(self._estimate_log)


# ----------------------------------------------------------------------------- ik-bc
class AdaptiveBacklashAgent(BacklashAgent):
    """ik-bc on the estimated plant: ``BacklashAgent`` whose inverse deadband takes each cable's
    take-up (half backlash plus stretch under the estimated load) from ``CableEstimator``, and
    which reads from the env only ``known_params``.

    Args:
        prior: prior values of ``ESTIMATED_FIELDS``.
        estimator: ``EstimatorConfig``.
        **law: ``InverseDeadband`` settings.
    """

    name = "ik-bc-adaptive"

    def __init__(
        self, prior: dict[str, float] | None = None, estimator: EstimatorConfig | None = None, **law: float
    ) -> None:
        super().__init__(**law)
        self.prior = dict(prior or {})
        self.estimator_config = estimator or EstimatorConfig()
        self.estimator: CableEstimator | None = None

    def reset(self, env: gym.Env) -> None:
        """Assume ``known_params`` (never the env's drawn params); start a new estimator."""
        assumed = known_params(env, self.prior)
        self._fixed_params = assumed  # the plant BacklashAgent.reset inverts
        super().reset(env)
        self.assumed = assumed
        self.estimator = CableEstimator(assumed, self.estimator_config)
        self._updates = True
        self._estimate_log: list[dict[str, Any]] = []

    def share(self, estimator: CableEstimator) -> None:
        """Act on ``estimator``, which another agent updates every step (until the next reset)."""
        self.estimator = estimator
        self._updates = False

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The inverse deadband's pulley action on the estimated take-up (the estimate updated
        first, unless it is shared)."""
        if self.estimator is None:
            raise RuntimeError("call reset(env) before act()")
        if self._updates:
            est = self.estimator.update(info)
            self._estimate_log.append(est.to_dict())
        q = np.asarray(info["joint_angles"], float)
        k = int(info["step"]) + 1
        # where gravity loads a cable, its edge sits the estimated take-up from the link, not the
        # law's running measurement (which follows every transient of the cable)
        loaded = np.abs(gravity_torques(q, self.law.params)) > self.law.load_threshold
        take_up = self.estimator.stretch(q)
        self.law.half = np.where(loaded, take_up, self.law.half)
        u = self.law.command(
            q,
            info["joint_velocities"],
            info["pulley_angles"],
            info["cable_tension"],
            self.path.angles(k),
            self.path.speeds(k),
        )
        u = u + np.where(loaded, self.law.side * (take_up - self.law.half), 0.0)
        self.law.half = np.where(loaded, take_up, self.law.half)
        return self._env.action_for(u)

    @property
    def estimate_history(self) -> list[dict[str, Any]]:
        return list(self._estimate_log)

    def stats(self) -> dict[str, Any]:
        return {"estimate": self.estimator.estimate.to_dict() if self.estimator is not None else None}


# ----------------------------------------------------------------------------- by world
def make_adaptive(**kwargs: Any) -> WorldMPCAgent:
    """``agents.make("nn-mpc-adaptive")``: ``AdaptiveMPCAgent`` (its arguments) wherever gravity
    loads the cables; where it does not (gravity 0, as the deadband surrogate was fitted: the
    Horizontal world) the deadband NN-MPC, as ``nn-mpc`` does, on ``known_params`` too. Chosen on
    every reset from the known gravity (``agents.nn_mpc.worlds``)."""
    static = AdaptiveMPCAgent(**kwargs)
    return WorldMPCAgent(static, name="nn-mpc-adaptive", known=lambda env: known_params(env, static.prior))
