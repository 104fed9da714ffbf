"""NN-MPC on the deadband surrogate: the controller for worlds where no load takes up the backlash.

Where gravity keeps every cable loaded the end effector is a static function of the pulley angles
and ``NNMPCAgent`` plans on that map. With ``gravity=0`` it is not: a link floats anywhere inside its
deadband, and which edge of the deadband touches it decides what a pulley move does. This agent plans
on the state-space surrogate ``agents.surrogates.DeadbandSurrogate`` (the links' angles and speeds,
the play of each cable, a tanh net for what moves a free link), from the measured state, each step:

1. **Nominal plan.** The inverse deadband (``agents.classical.InverseDeadband``: the edge of each
   deadband that drives its link, brought onto it gently) is run on the surrogate along the
   reference's joint path (``JointPath``) for Np steps: pulley angles U_nom (rate limited as the
   plant limits them) and the predicted end effector Y_nom. The first step acts on the measured
   state (and updates the law's sides and measured backlash); the later ones on predicted states,
   on a copy of the law.
2. **Linearisation along the horizon.** The surrogate's Jacobians along that plan give
   dY/dU, a different linear model at every step of the horizon (the clips contribute their active
   branch: an engaged link moves with its pulley, a free one does not).
3. **QP.** The condensed QP of ``agents.nn_mpc.qp`` (DAQP) plans the deviation D from the nominal,
   U = U_nom + D with D changing over the first Nc steps and held after: min w_y |Y - R|^2 +
   w_u |D|^2 + w_du |dD|^2 with Y = Y_nom + (dY/dU) D, |D| <= ``deviation`` (the trust region of the
   linearisation), |dD| <= the rate limit, soft output bounds.
4. U_nom_1 + D_1 goes to the env through ``env.action_for`` (the rate limit). A failed solve
   applies the nominal step (counted in ``stats()["solver_failures"]``).

The trust region follows the model's own one-step error, measured every step (the state it predicted
for now against the measured one): on a plant it was not fitted on (a payload, other cables) the QP
may deviate less from the nominal plan, and not at all once the error passes ten times
``model_tolerance`` (``stats()["nominal_steps"]``).

The surrogate is picked by world: ``load_surrogate(kind="deadband")`` gives the shipped one, fitted
at ``gravity=0`` (its ArmParams are in its metadata); ``agents.nn_mpc.worlds`` runs this agent in
that world.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.classical import InverseDeadband, JointPath, unwrapped_cdra
from agents.nn_mpc.qp import CondensedMPC, QPSettings, StepData
from agents.surrogates import ChainSurrogate, DeadbandSurrogate, check_params, fitted_params, load_surrogate
from agents.sysid.metrics import DEFAULT_HORIZON
from cdra_gym.physics import JOINTS, ArmParams
from cdra_gym.physics.actuation import realised_pulley_angles

TRUST_LEVELS = (1.0, 0.5, 0.25, 0.1)
"""Fractions of ``deviation`` the QP may use, one prebuilt QP each."""


class DeadbandMPCAgent:
    """NN-MPC on the deadband surrogate (see the module docstring).

    Args:
        surrogate: a ``DeadbandSurrogate`` (or a ``ChainSurrogate``, the rigid chain: docs/mpc.md
            measures both), a path to one, or None for the shipped deadband model.
        prediction_horizon: Np, steps of predicted output.
        control_horizon: Nc, free moves (the inputs follow the nominal's offsets after it).
        output_weight: w_y, per m^2.
        input_weight: w_u, per rad^2, towards the nominal plan.
        rate_weight: w_du, per rad^2, on the changes of the deviation from step to step.
        deviation: the largest deviation from the nominal plan (rad per pulley): the trust region of
            the linearisation.
        model_tolerance: the model's one-step error (rad, largest over the links, averaged over
            ``error_window`` steps) up to which the whole trust region is used; past it the region
            shrinks in proportion (through ``TRUST_LEVELS``), and below the smallest level the nominal
            plan is applied alone.
        error_window: steps of the running mean of the model's one-step error.
        params: the nominal plant (default: the env's configured ``ArmParams``).
        law: keyword settings of the ``InverseDeadband`` that makes the nominal plan.
    """

    name = "nn-mpc"

    def __init__(
        self,
        surrogate: DeadbandSurrogate | ChainSurrogate | str | Path | None = None,
        prediction_horizon: int = DEFAULT_HORIZON,
        control_horizon: int = 5,
        output_weight: float = 1.0,
        input_weight: float = 0.1,
        rate_weight: float = 1.0,
        deviation: float = 0.02,
        model_tolerance: float = 2e-4,
        error_window: int = 20,
        params: ArmParams | None = None,
        law: dict[str, float] | None = None,
    ) -> None:
        if surrogate is None or isinstance(surrogate, (str, Path)):
            surrogate = load_surrogate(surrogate, kind=None if surrogate is not None else "deadband")
        if not isinstance(surrogate, (DeadbandSurrogate, ChainSurrogate)):
            raise ValueError(
                "DeadbandMPCAgent needs a state-space surrogate (deadband or chain), got kind "
                f"{getattr(surrogate, 'kind', type(surrogate).__name__)!r}"
            )
        self.surrogate = surrogate
        for label, value in (("prediction_horizon", prediction_horizon), ("control_horizon", control_horizon)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{label} must be a positive integer, got {value!r}")
        if control_horizon > prediction_horizon:
            raise ValueError(
                f"control_horizon ({control_horizon}) must not exceed prediction_horizon ({prediction_horizon})"
            )
        if not (math.isfinite(output_weight) and output_weight > 0):
            raise ValueError(f"output_weight must be finite and > 0, got {output_weight!r}")
        for label, value in (("input_weight", input_weight), ("rate_weight", rate_weight)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{label} must be finite and >= 0, got {value!r}")
        self.np_, self.nc = int(prediction_horizon), int(control_horizon)
        self.weights = (float(output_weight), float(input_weight), float(rate_weight))
        if not (math.isfinite(deviation) and deviation > 0):
            raise ValueError(f"deviation must be finite and > 0, got {deviation!r}")
        self.deviation = float(deviation)
        if not (math.isfinite(model_tolerance) and model_tolerance > 0):
            raise ValueError(f"model_tolerance must be finite and > 0, got {model_tolerance!r}")
        if isinstance(error_window, bool) or not isinstance(error_window, int) or error_window < 1:
            raise ValueError(f"error_window must be a positive integer, got {error_window!r}")
        self.model_tolerance = float(model_tolerance)
        self.error_window = int(error_window)
        self._fixed_params = params
        self._law_settings = dict(law or {})
        InverseDeadband(params or ArmParams(), **self._law_settings)  # settings checked at construction
        tri = np.tril(np.ones((self.np_, self.nc)))
        self._sel = np.kron(tri, np.eye(3))  # (3 Np, 3 Nc): u_{t+j} - u_t from the moves
        self._env = None

    # ------------------------------------------------------------------ episode
    def reset(self, env: gym.Env, params: ArmParams | None = None) -> None:
        """Read the reference of the (unwrapped) env; build the QP for the plant ``params`` (default:
        the ``params`` given at construction, else the env's configured ``base_params``)."""
        base = unwrapped_cdra(env)
        self._env = base
        p = self.params = params or self._fixed_params or base.base_params
        fitted = fitted_params(self.surrogate)
        self.mismatch = check_params(fitted, p, "the deadband surrogate") if fitted is not None else []
        self.law = InverseDeadband(p, **self._law_settings)
        self.path = JointPath(base.reference, p)
        w_y, w_u, w_du = self.weights
        self.settings = QPSettings(
            prediction_horizon=self.np_,
            control_horizon=self.nc,
            u_min=-self.deviation,
            u_max=self.deviation,
            du_max=p.pulley_rate_limit,
            output_weight=w_y,
            input_weight=w_u,
            rate_weight=w_du,
        )
        # one QP per trust level: the deviation bound scaled down where the model predicts badly
        self._qps = {
            level: CondensedMPC(replace(self.settings, u_min=-level * self.deviation, u_max=level * self.deviation))
            for level in TRUST_LEVELS
        }
        self.qp = self._qps[TRUST_LEVELS[0]]  # the whole trust region
        self._x_pred: np.ndarray | None = None
        self.model_error = 0.0
        self._step_ms: list[float] = []
        self._failures = 0
        self._nominal_steps = 0
        self.last_step_data: StepData | None = None

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The pulley action (env units) for this step; needs info's joint_angles, joint_velocities,
        pulley_angles, cable_tension and step."""
        if self._env is None:
            raise RuntimeError("call reset(env) before act()")
        t0 = time.perf_counter()
        x_now = self.surrogate.initial_state(np.cumsum(info["joint_angles"]), np.cumsum(info["joint_velocities"]))
        if self._x_pred is not None:  # how well did the model predict this step?
            err = float(np.abs(x_now[:3] - self._x_pred[:3]).max())
            self.model_error += (err - self.model_error) / self.error_window
        u_nom, y_nom, jac = self._nominal(info)
        n = self.np_
        # the QP plans the deviation d from the nominal plan: u_{t+j} = U_nom_j + d_j, d_0 = 0 and
        # d held after Nc; so its "inputs" start at 0, its input target is 0 and Y = Y_nom + G dD
        data = StepData(
            y_free=y_nom,
            A=np.zeros((0, 2, 2)),
            B=np.zeros((1, 2, 3)),
            reference=self._env.reference_window(n, start=int(info["step"]) + 1),
            u_prev=np.zeros(3),
            u_nominal=np.zeros(3),
            G=jac.reshape(2 * n, 3 * n) @ self._sel,
        )
        self.last_step_data = data
        trust = 1.0 if self.model_error <= self.model_tolerance else self.model_tolerance / self.model_error
        level = max((lv for lv in TRUST_LEVELS if lv <= trust), default=None)
        if level is None:  # the model does not fit this plant: the nominal plan alone
            self._nominal_steps += 1
            u = u_nom[0]
        else:
            res = self._qps[level].solve(data)
            if res.ok:
                u = u_nom[0] + res.moves[0]
            else:
                self._failures += 1
                u = u_nom[0]
        u_now = np.asarray(info["pulley_angles"], dtype=float)
        self._x_pred = self.surrogate.step(x_now, realised_pulley_angles(u, u_now, self.params))
        action = self._env.action_for(u)
        self._step_ms.append((time.perf_counter() - t0) * 1e3)
        return action

    def _nominal(self, info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """U_nom (Np, 3), Y_nom (Np, 2) and dY_k/dU_j (Np, 2, Np, 3) along the inverse deadband's
        plan on the surrogate, from the measured state."""
        p, m, n = self.params, self.surrogate, self.np_
        k0 = int(info["step"]) + 1
        q = np.asarray(info["joint_angles"], dtype=float)
        dq = np.asarray(info["joint_velocities"], dtype=float)
        u = np.asarray(info["pulley_angles"], dtype=float)
        cmd = self.law.command(q, dq, u, info["cable_tension"], self.path.angles(k0), self.path.speeds(k0))
        law = copy.copy(self.law)  # the later steps plan on a copy: sides and backlash are measured
        x = m.initial_state(np.cumsum(q), np.cumsum(dq))
        u_nom, xs = np.empty((n, 3)), np.empty((n, 6))
        sens = np.zeros((6, 3 * n))
        jac = np.zeros((n, 2, n, 3))
        no_tension = np.zeros(3)
        for j in range(n):
            if j:
                phi, w = x[:3], x[3:]
                k = k0 + j
                cmd = law.command(JOINTS @ phi, JOINTS @ w, u, no_tension, self.path.angles(k), self.path.speeds(k))
            u = realised_pulley_angles(cmd, u, p)
            u_nom[j] = u
            x, a_mat, b_mat = m.step_and_jacobians(x, u)
            xs[j] = x
            sens[:, : 3 * j] = a_mat @ sens[:, : 3 * j]
            sens[:, 3 * j : 3 * j + 3] = b_mat
            jac[j, :, : j + 1] = (m.output_jacobian(x)[:, :3] @ sens[:3, : 3 * j + 3]).reshape(2, j + 1, 3)
        return u_nom, m.output(xs), jac

    def stats(self) -> dict[str, Any]:
        """Per-episode figures: controller time per step (median, p99, ms) and solver failures."""
        ms = np.asarray(self._step_ms or [np.nan])
        return {
            "step_ms_median": float(np.median(ms)),
            "step_ms_p99": float(np.percentile(ms, 99)),
            "solver_failures": int(self._failures),
            "nominal_steps": int(self._nominal_steps),
            "model_error_rad": float(self.model_error),
            "params_mismatch": list(self.mismatch),
        }
