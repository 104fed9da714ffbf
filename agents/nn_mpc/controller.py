"""The NN-MPC agent (the paper's section 2.4): linearise the surrogate, solve the QP, act.

Every 5 ms step: read the measured end effector y_t and pulley angles u_t from ``info``; the
predictor evaluates the surrogate there (``agents.nn_mpc.predictors``) and the output-disturbance
estimate d = y_t - model(y_t) follows (``disturbance``: offset-free feedback, MATLAB MPC's default);
the input target gives the inputs the input weight pulls towards (``target``); the QP of Eq. (2)
with Table 3's settings around u_t is solved (``qp``: hand-condensed DAQP by default, or the cvxpy
DPP formulation), and its first move is returned as an action in the env's action space. A failed
or infeasible solve never stops the loop: the last applied move is repeated, the shifted previous
plan after it, and the failure is counted. Past ``fallback_error`` the safeguard's backup law acts
(``safeguard``). ``MPCConfig`` sets every part; ``NNMPCAgent.reset`` assembles them for the plant
the env describes (``KnownPlant``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np

from agents.classical import IKPIAgent
from agents.nn_mpc.disturbance import OutputDisturbance
from agents.nn_mpc.predictors import AffineRLS, Predictor, make_predictor
from agents.nn_mpc.qp import TABLE3, CondensedMPC, CvxpyMPC, QPSettings, StepData, make_qp
from agents.nn_mpc.safeguard import Safeguard
from agents.nn_mpc.target import InputTarget, NominalTarget, ReferenceInverse, ReferenceTarget
from agents.surrogates import fitted_params, load_surrogate
from cdra_gym.envs.randomize import box_corners
from cdra_gym.physics import DEFAULT_ACCEL_LIMIT, ArmParams, gravity_torques, holding_pulley_angles

PRESETS = ("default", "paper")
BACKENDS = ("daqp", "cvxpy")
ONLINE_UPDATES = ("none", "rls")
INPUT_TARGETS = ("reference", "nominal")
ESTIMATOR_MARGIN = 0.25
"""The estimator's bandwidth as a fraction of twice the slowest cable mode's settling rate (the
margin measured on cables of damping ratio 0.1 to 50, docs/mpc.md)."""


@dataclass(frozen=True)
class MPCConfig:
    """NN-MPC settings, by the part they set: the QP (horizons, bounds, weights, backend), the input
    target, the disturbance estimator, the safeguard and the predictor. Table 3's settings are
    ``TABLE3``'s (the QP settings of ``agents.nn_mpc.qp``, their one home); bounds of None are read
    from the plant's ``ArmParams``. docs/mpc.md holds the measurements behind each choice."""

    preset: str = "default"
    """"paper": |u| <= joint_limit (pi/3, Table 3's input bound); "default": |u| <= pulley_range (pi),
    the bound the pulleys really have (with gravity the links hang pi/6 below their pulleys, so the
    tasks need pulley angles beyond pi/3; docs/mpc.md measures it)."""
    prediction_horizon: int = TABLE3.prediction_horizon
    """Np: steps of predicted output the QP scores against the reference (Table 3)."""
    control_horizon: int = TABLE3.control_horizon
    """Nc: free moves of the plan; the inputs are held after it (Table 3)."""
    u_bound: float | None = None
    """|u| bound in rad; None: from the preset and ArmParams."""
    du_bound: float | None = None
    """|du| bound per step in rad; None: ArmParams.pulley_rate_limit (pi/16, Table 3)."""
    y_bound: float = TABLE3.y_max
    """Soft bound of each end-effector coordinate, |y| <= y_bound + slack, m (Table 3)."""
    output_weight: float = TABLE3.output_weight
    """w_y: weight of the squared distance of the predicted end effector from the reference, per m^2
    (Table 3)."""
    input_weight: float = TABLE3.input_weight
    """w_u: weight of the squared distance of the planned inputs from the input target
    (``input_target``), per rad^2 (Table 3)."""
    rate_weight: float = TABLE3.rate_weight
    """w_du: weight of the squared moves of the plan, per rad^2 (Table 3)."""
    slack_weight: float = TABLE3.slack_weight
    """rho: weight of the squared slack of the soft output bound, per m^2."""
    accel_bound: float | None = DEFAULT_ACCEL_LIMIT
    """Largest change of pulley speed between the last applied move and the next, rad/s^2 (None:
    none; Table 3 has none): the cables' dampers turn a sudden pulley speed into a torque impulse
    that throws the links off their cables (docs/mpc.md)."""
    joint_constraints: bool = True
    """Bound the joint angles estimated from the pulley angles by ArmParams.joint_limit (the tasks
    need joints at their stops; without the bound the pulleys wind past a stopped link and the
    surrogate, linearised there, leads the loop astray). Table 3 has no such constraint."""
    backend: str = "daqp"
    """"daqp" (hand-condensed QP, fast) or "cvxpy" (DPP formulation, the reference)."""
    cvxpy_solver: str = "OSQP"
    """Solver behind the cvxpy backend: OSQP with tight tolerances and polishing (measured here on
    recorded circle QPs: 7.7 ms and a first move within 3e-13 rad of DAQP's, against CLARABEL 32 ms
    and cvxpy's own DAQP interface 76 ms)."""
    input_target: str = "reference"
    """Target of the input weight: "reference", the surrogate inverted along the previewed reference
    (feed-forward; it also moves the arm off the stretched, singular home pose), or "nominal", the
    pulley angles at reset (Table 3's "Target: nominal")."""
    target_speed: float | None = 1.0
    """Largest speed of the input target, rad/s (None: unlimited); see ReferenceInverse.max_step."""
    centring_gain: float = 0.5
    """Null-space gain that keeps the input target's joints mid-range; see ReferenceInverse.null_gain."""
    disturbance_gain: float | None = None
    """Gain of the output-disturbance estimator d += gain (y - model - d), in (0, 1]: 1 takes the whole
    last model error (deadbeat). None: ``estimator_gain(params)``, from the plant's cables: the
    estimator closes a loop around the surrogate, which has no cable dynamics, and a loop faster than
    the slowest cable mode settles pumps that mode into a growing oscillation (docs/mpc.md)."""
    max_disturbance_gain: float = 0.03
    """Largest plant-derived gain (0.03: a 170 ms time constant at the 5 ms step); a faster estimator
    winds the pulleys against links held by their stops on a stiff, heavily damped cable (docs/mpc.md)."""
    fallback_error: float | None = 0.2
    """Safeguard threshold, m: once the measured end-effector error exceeds it, the safeguard's
    backup law (``agents.nn_mpc.safeguard``; ik-pi here, from the measured pose, its moves held to the
    MPC's bounds) acts for the rest of the episode; None: never. It lies above the start transients
    of a soft cable with a heavy payload and below a diverging loop (docs/mpc.md)."""
    params_shift: bool = True
    """Correct a static surrogate for the plant's ArmParams where they differ from those it was fitted
    on: the pulley angles that hold the measured pose differ by the change of the backlash taken up
    against gravity and of the cables' stretch under the load (``holding_offset``); the model is
    evaluated at u minus that difference. A changed backlash or a soft cable with a payload otherwise
    leaves an offset that only the slow disturbance estimator removes."""
    online_update: str = "none"
    """"none", or "rls": recursive least squares on an affine output correction beside the surrogate."""
    rls_forgetting: float = 0.998
    """Forgetting factor of the RLS update (memory ~ 1 / (1 - lambda) steps)."""

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {PRESETS}, got {self.preset!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.online_update not in ONLINE_UPDATES:
            raise ValueError(f"online_update must be one of {ONLINE_UPDATES}, got {self.online_update!r}")
        if self.input_target not in INPUT_TARGETS:
            raise ValueError(f"input_target must be one of {INPUT_TARGETS}, got {self.input_target!r}")
        if self.disturbance_gain is not None and not 0.0 < self.disturbance_gain <= 1.0:
            raise ValueError(f"disturbance_gain must be None or in (0, 1], got {self.disturbance_gain!r}")
        if not 0.0 < self.max_disturbance_gain <= 1.0:
            raise ValueError(f"max_disturbance_gain must be in (0, 1], got {self.max_disturbance_gain!r}")
        if self.fallback_error is not None and not (math.isfinite(self.fallback_error) and self.fallback_error > 0):
            raise ValueError(f"fallback_error must be None or finite and > 0 m, got {self.fallback_error!r}")
        for name in ("u_bound", "du_bound"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be None or finite and > 0, got {v!r}")

    def estimator_gain(self, params: ArmParams | list[ArmParams]) -> float:
        """The disturbance estimator's gain for a plant (or the slowest of several plants, such as
        the corners of a randomised box): ``disturbance_gain`` if set, else a quarter of twice the
        slowest cable mode's settling rate per step, ``0.25 * 2 * slow_cable_rate * control_dt``,
        at most ``max_disturbance_gain``. The quarter is the margin measured on cables of damping
        ratio 0.1 to 50 (docs/mpc.md)."""
        if self.disturbance_gain is not None:
            return self.disturbance_gain
        plants = params if isinstance(params, list) else [params]
        rate = min(p.slow_cable_rate * p.control_dt for p in plants)
        return float(min(self.max_disturbance_gain, ESTIMATOR_MARGIN * 2.0 * rate))

    def qp_settings(self, params: ArmParams) -> QPSettings:
        """The QP's settings for a plant: the bounds come from ArmParams unless set here."""
        if self.u_bound is not None:
            ub = self.u_bound
        else:
            ub = params.joint_limit if self.preset == "paper" else params.pulley_range
        dub = self.du_bound if self.du_bound is not None else params.pulley_rate_limit
        return QPSettings(
            prediction_horizon=self.prediction_horizon,
            control_horizon=self.control_horizon,
            u_min=-ub,
            u_max=ub,
            du_max=dub,
            y_min=-self.y_bound,
            y_max=self.y_bound,
            output_weight=self.output_weight,
            input_weight=self.input_weight,
            rate_weight=self.rate_weight,
            slack_weight=self.slack_weight,
            joint_bound=params.joint_limit if self.joint_constraints else None,
            ddu_max=None if self.accel_bound is None else self.accel_bound * params.control_dt**2,
        )


@dataclass(frozen=True)
class KnownPlant:
    """What the NN-MPC knows of the plant an env presents, read at reset."""

    params: ArmParams
    """The plant its QP bounds, rest pose and surrogate check are read from (the nominal agent: the
    env's ``params``, which only the bounds and the rest pose read; the adaptive one: its assumption)."""
    nominal: ArmParams
    """The configured plant the model's input shift is computed for (``holding_offset``)."""
    corners: list[ArmParams]
    """Every plant a reset may present (the corners of the env's randomisation box, or the nominal
    alone): the disturbance estimator's gain is the slowest one's."""

    @classmethod
    def of(cls, env: Any) -> KnownPlant:
        """The env's own description: its params, its configured base_params and the corners of its
        randomisation box around them (the box is the env's public configuration, not the draw)."""
        return cls(params=env.params, nominal=env.base_params, corners=box_corners(env.base_params, env.randomize))


class NNMPCAgent:
    """The NN-MPC reference controller, an Agent (``reset(env)``, ``act(obs, info)``), assembled
    from its parts at every reset:

    * a **predictor** (``agents.nn_mpc.predictors``: the surrogate linearised at the measured
      inputs, static or NARX, with an optional online correction);
    * the **output-disturbance estimator** (``agents.nn_mpc.disturbance``), its gain from the
      slowest plant the env may present;
    * an **input target** (``agents.nn_mpc.target``: the inverted reference or the nominal inputs);
    * the **QP** (``agents.nn_mpc.qp``: condensed DAQP or cvxpy), built once per settings;
    * a **safeguard** (``agents.nn_mpc.safeguard``): past ``fallback_error`` the ik-pi law.

    Args:
        surrogate: a surrogate object (``kind`` "static" or "dynamic", see ``agents.surrogates``), a
            path to a saved one, or None for the shipped default static surrogate.
        config: the MPC settings (``MPCConfig``); keyword overrides may be given instead.
        name: the agent's name in results.
        static_surrogate: the static surrogate the input target inverts when ``surrogate`` is
            dynamic (None: the shipped one, loaded when needed).
        **overrides: MPCConfig fields, e.g. ``preset="paper"``, ``backend="cvxpy"``.

    It acts in every action mode: the planned move becomes an action through the env's inverse map
    (``env.unwrapped.action_for``). In "acceleration" mode ``accel_bound`` must not exceed the env's
    ``accel_limit`` (both ``DEFAULT_ACCEL_LIMIT`` by default), so that the applied move is realised.

    After an episode, ``stats()`` reports solver failures, slack use and the disturbance estimate.
    """

    def __init__(
        self,
        surrogate: Any = None,
        config: MPCConfig | None = None,
        name: str = "nn-mpc",
        static_surrogate: Any = None,
        **overrides: Any,
    ) -> None:
        cfg = config or MPCConfig()
        if overrides:
            cfg = replace(cfg, **overrides)
        self.config = cfg
        self.name = name
        self._surrogate_spec = surrogate
        self.static_surrogate = static_surrogate
        self.surrogate = surrogate if _is_surrogate(surrogate) else None
        self._qp: CondensedMPC | CvxpyMPC | None = None
        self._qp_key: tuple | None = None
        self._last_data: StepData | None = None
        self.env: Any = None
        self.safeguard: Safeguard | None = None
        self.failures = 0
        self.failure_steps: list[int] = []

    # ------------------------------------------------------------------ Agent API
    def reset(self, env: gym.Env) -> None:
        """Read what the env tells of its plant, assemble the parts for it, start the episode."""
        base = env.unwrapped
        for attr in _ENV_API:
            if not hasattr(base, attr):
                raise ValueError(f"NNMPCAgent needs an env with .{attr} (a CDRA env), got {type(base).__name__}")
        self._check_action_mode(base)
        self.env = base
        plant = self.known_plant(env)
        self.params = plant.params
        self.action_mode = base.action_mode
        if self.surrogate is None:
            self.surrogate = _load(self._surrogate_spec, plant.params)
        self.settings = self.config.qp_settings(self.params)
        self.disturbance = OutputDisturbance(self.config.estimator_gain(plant.corners))
        self._nominal = plant.nominal  # a randomised env's draw stays unknown
        self._fitted = self._fitted_plant()
        self.safeguard = self._make_safeguard(env)
        online = AffineRLS(self.config.rls_forgetting) if self.config.online_update == "rls" else None
        self.predictor: Predictor = make_predictor(self.surrogate, online)
        self.target = self._make_target()
        self._qp = self._make_qp()
        self.failures = 0
        self.failure_steps = []
        self._plan: np.ndarray | None = None
        self._last_data = None
        self._started = False
        self._log: dict[str, list] = {"disturbance": [], "slack": [], "du": []}

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The first move of the optimal plan, as an action in the env's action space (after the
        safeguard tripped, the backup's action)."""
        if self.env is None:
            raise RuntimeError("call reset(env) before act()")
        if self.safeguard is not None and self.safeguard.engaged(info):
            action = self.safeguard.act(obs, info)
            return self._bounded(info, action) if self.safeguard.bounded else action
        return self._mpc_act(info)

    # ------------------------------------------------------------------ the parts
    def known_plant(self, env: gym.Env) -> KnownPlant:
        """What the agent takes the plant to be: the env's own description (``KnownPlant.of``)."""
        return KnownPlant.of(env.unwrapped)

    def _fitted_plant(self) -> ArmParams | None:
        """The plant a static surrogate was fitted on, where the input shift is to correct for it
        (``params_shift``; None: no shift)."""
        if not (self.config.params_shift and getattr(self.surrogate, "kind", None) == "static"):
            return None
        fitted = fitted_params(self.surrogate)
        return None if fitted == self._nominal else fitted  # no shift to compute

    def _make_safeguard(self, env: gym.Env) -> Safeguard | None:
        """The hand-over to ik-pi past ``fallback_error`` (None: never), reset for ``env``."""
        if self.config.fallback_error is None:
            return None
        guard = Safeguard(self.config.fallback_error, IKPIAgent())
        guard.reset(env)  # from the pose the env started the arm at (a surrogate plant too)
        return guard

    def _make_target(self) -> InputTarget:
        """The input target of ``input_target``: the inverted reference (on the static surrogate,
        the prediction model's or ``static_surrogate``) or the nominal inputs."""
        if self.config.input_target != "reference":
            return NominalTarget()
        static = self.surrogate if getattr(self.surrogate, "kind", None) == "static" else self._static_for_target()
        max_step = None if self.config.target_speed is None else self.config.target_speed * self.params.control_dt
        s = self.settings
        inverse = ReferenceInverse(
            static, s.u_min, s.u_max, null_gain=self.config.centring_gain, max_step=max_step, joint_bound=s.joint_bound
        )
        return ReferenceTarget(inverse)

    def _make_qp(self) -> CondensedMPC | CvxpyMPC:
        """The QP for the settings and the predictor's orders (the last one again where they are unchanged)."""
        key = (self.settings, self.config.backend, self.predictor.na, self.predictor.nb)
        if self._qp is not None and self._qp_key == key:
            return self._qp
        kwargs: dict[str, Any] = {}
        if self.config.backend == "cvxpy":
            kwargs = {"solver": self.config.cvxpy_solver, "solver_options": _cvxpy_options(self.config.cvxpy_solver)}
        self._qp_key = key
        return make_qp(self.settings, self.config.backend, na=self.predictor.na, nb=self.predictor.nb, **kwargs)

    # ------------------------------------------------------------------ one step
    def _shift(self, info: dict[str, Any]) -> np.ndarray:
        """The model's input shift at the measured pose (0 without params_shift, for a dynamic
        surrogate, or where the plant does not report its joints)."""
        q = np.asarray(info.get("joint_angles", np.full(3, np.nan)), float)
        if self._fitted is None or not np.all(np.isfinite(q)):
            return np.zeros(3)
        return holding_offset(q, self._nominal, self._fitted)

    def _start(self, y: np.ndarray, u: np.ndarray, info: dict[str, Any]) -> None:
        """The first step: the predictor, the rest pose and the input target start at the measurement."""
        self.predictor.reset(y, u)
        self._u_rest = holding_pulley_angles(np.zeros(3), self.params)  # all joints 0
        self._du_prev = np.zeros(3)  # at rest
        self.target.reset(u, self._u_rest, self._shift(info))
        self._started = True

    def _mpc_act(self, info: dict[str, Any]) -> np.ndarray:
        y = np.asarray(info["ee_pos"], float)
        u = np.asarray(info["pulley_angles"], float)
        t = int(info["step"])
        s = self.settings
        if not self._started:
            self._start(y, u, info)
        shift = self._shift(info)
        um = u - shift  # where the fitted model holds the pose the plant holds at u
        y_model = self.predictor.observe(y, um)
        d = self.disturbance.update(y, y_model, restart=t == 0)
        free, a_mats, b_mats = self.predictor.linearise(s.prediction_horizon, y_model, um)
        ref = self.env.reference_window(s.prediction_horizon, start=t + 1)
        data = StepData(
            y_free=free + d,
            A=a_mats,
            B=b_mats,
            reference=ref,
            u_prev=u,
            u_nominal=self.target.window(ref, t + 1, shift),
            u_rest=self._u_rest,
            du_prev=self._du_prev,
        )
        self._last_data = data
        res = self._qp.solve(data)
        if res.ok:
            plan = res.moves
        else:
            self.failures += 1
            self.failure_steps.append(t)
            plan = self._fallback_plan()
        du = np.clip(plan[0], -s.du_max, s.du_max)
        du = np.clip(u + du, s.u_min, s.u_max) - u  # never leave the input bounds, even on fallback
        self._plan = plan
        self._du_prev = du
        self._log["disturbance"].append(d.copy())
        self._log["slack"].append(res.slack if res.ok else np.nan)
        self._log["du"].append(du)
        return self._to_action(u, du)

    def _bounded(self, info: dict[str, Any], backup: np.ndarray) -> np.ndarray:
        """The backup's move, within the rate, input and acceleration bounds of the MPC's own."""
        s = self.settings
        u = np.asarray(info["pulley_angles"], float)
        du = np.clip(self.env.pulley_targets_for(backup) - u, -s.du_max, s.du_max)
        if s.ddu_max is not None:
            du = np.clip(du, self._du_prev - s.ddu_max, self._du_prev + s.ddu_max)
        du = np.clip(u + du, s.u_min, s.u_max) - u
        self._du_prev = du
        return self._to_action(u, du)

    # ------------------------------------------------------------------ reporting
    @property
    def qp(self) -> CondensedMPC | CvxpyMPC:
        """The QP the agent solves each step (built by ``reset``), e.g. to time or check its solves."""
        if self._qp is None:
            raise RuntimeError("call reset(env) before reading the agent's qp")
        return self._qp

    @property
    def last_step_data(self) -> StepData | None:
        """The QP data of the last MPC step (None before the first, or while the safeguard acts)."""
        return self._last_data

    @property
    def disturbance_gain(self) -> float:
        """The disturbance estimator's gain this step."""
        return self.disturbance.gain

    @property
    def fallback_step(self) -> int | None:
        """The step at which the safeguard took the arm (None: it did not)."""
        return None if self.safeguard is None else self.safeguard.step

    def stats(self) -> dict[str, Any]:
        """Solver failures, their steps, the largest slack (m) and disturbance estimate (m)."""
        dist = np.array(self._log["disturbance"]) if self._log["disturbance"] else np.zeros((0, 2))
        slack = np.array(self._log["slack"], float)
        return {
            "fallback_step": self.fallback_step,
            "disturbance_gain": self.disturbance_gain,
            "solver_failures": int(self.failures),
            "failure_steps": list(self.failure_steps[:50]),
            "max_slack_m": float(np.nanmax(slack)) if np.any(np.isfinite(slack)) else 0.0,
            "max_disturbance_m": float(np.abs(dist).max()) if len(dist) else 0.0,
            "config": asdict(self.config),
        }

    # ------------------------------------------------------------------ helpers
    def _check_action_mode(self, env: Any) -> None:
        if env.action_mode != "acceleration":
            return
        limit = getattr(env, "accel_limit", None)
        bound = self.config.accel_bound
        if limit is None or bound is None or bound > limit:
            raise ValueError(
                f"NNMPCAgent in action_mode 'acceleration' needs accel_bound <= the env's accel_limit "
                f"({limit!r} rad/s^2) so that its moves are realised, got accel_bound={bound!r}"
            )

    def _static_for_target(self) -> Any:
        """The static surrogate that feeds the input target when the prediction model is dynamic."""
        if self.static_surrogate is None:
            self.static_surrogate = _load(None, self.params)
        return self.static_surrogate

    def _fallback_plan(self) -> np.ndarray:
        """The previous plan shifted by one step (its last move repeated as zero), or hold; its
        first move is the move last applied, so the pulley speeds do not jump: the previous plan's
        next move may differ from its first by several rad/s, which throws the links off their
        cables."""
        s = self.settings
        if self._plan is None:
            return np.zeros((s.control_horizon, s.n_u))
        plan = np.vstack([self._plan[1:], np.zeros((1, s.n_u))])
        plan[0] = self._du_prev
        return plan

    def _to_action(self, u: np.ndarray, du: np.ndarray) -> np.ndarray:
        """The env's action for the move du (rad); where float32 rounding would put the commanded
        target across an input bound, the action is moved back by one float32 step (the target
        rises with the action in every mode)."""
        s = self.settings
        a32 = self.env.action_for(u + du)
        for _ in range(4):
            commanded = self.env.pulley_targets_for(a32)
            high, low = commanded > s.u_max, commanded < s.u_min
            if not (high.any() or low.any()):
                break
            a32[high] = np.nextafter(a32[high], np.float32(-1.0))
            a32[low] = np.nextafter(a32[low], np.float32(1.0))
        return a32


def holding_offset(q: np.ndarray, plant: ArmParams, fitted: ArmParams) -> np.ndarray:
    """How much farther (rad) each pulley must turn to hold the joints at ``q`` on ``plant`` than on
    ``fitted``: the link rests on the loaded edge of its deadband, backlash / 2 from the pulley, and
    the cable stretches by its load over its stiffness. The loaded side is the plant's where gravity
    loads the link, else the fitted plant's (a horizontal arm has no loaded side)."""

    def needed(p: ArmParams, side: np.ndarray) -> np.ndarray:
        load = np.abs(gravity_torques(q, p))
        return side * (p.backlash / 2 + np.minimum(load, p.cable_max_torque) / p.cable_stiffness)

    tau_plant, tau_fitted = gravity_torques(q, plant), gravity_torques(q, fitted)
    side_fitted = np.where(tau_fitted > 0, -1.0, 1.0)
    side = np.where(tau_plant > 0, -1.0, np.where(tau_plant < 0, 1.0, side_fitted))
    return needed(plant, side) - needed(fitted, side_fitted)


_ENV_API = (
    "base_params",
    "randomize",
    "action_mode",
    "reference",
    "reference_window",
    "action_for",
    "pulley_targets_for",
)
"""What the agent reads of any env (a CDRA env's public API; ``params``, the episode's draw, only
``KnownPlant.of`` reads)."""


def _cvxpy_options(solver: str) -> dict[str, Any]:
    # OSQP at its default eps (1e-3) gets the first move wrong by tenths of a rad: tighten and polish
    if solver == "OSQP":
        return {"eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True, "max_iter": 20000}
    if solver == "CLARABEL":
        return {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
    return {}


def _is_surrogate(obj: Any) -> bool:
    return obj is not None and hasattr(obj, "kind")


def _load(spec: Any, params: ArmParams) -> Any:
    """A surrogate from a path, or the shipped static one for None (checked against ``params``)."""
    if spec is None:
        return load_surrogate(None, kind="static", params=params)
    return load_surrogate(spec, kind=None, params=params)  # a file says its own kind
