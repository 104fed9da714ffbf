"""Online identification of the cables and the payload from what the arm measures.

Under gravity each link rests on the loaded edge of its cable's deadband, and the cable stretches
under the load it carries. With delta_i = u_i - phi_i the pulley angle minus the link's absolute
angle (minus the observation's deflection), s_i the loaded side (+1 where the weight pulls the link
down, ``holding_pulley_angles``' convention) and tau_i the gravity torque the cable carries
(``gravity_torques``), the elasto-backlash law (docs/physics.md) says, while the cable is engaged:

    s_i delta_i = h_i + (|tau_i| - c de_i/dt) / k,       |tau_i| = g |cos phi_i| (a_i + m L)

with h_i the half backlash of cable i, k and c the cable's stiffness and damping, m the payload, L
the link length and a_i the links' own lever (link masses outboard of joint i). That is linear in

    theta = [h_C, h_B, h_A, 1/k, m/k, c/k]

with regressors [e_i, g |cos phi_i| a_i, g |cos phi_i| L, -de_i/dt] per cable and step, which
``CableEstimator`` solves by exponentially weighted least squares with a prior (so an unexcited
direction keeps its prior instead of winding up, as plain RLS with forgetting does). The backlash
shows from the first measurement on; the stiffness, the payload and the damping need the link
angles to move (the cos phi_i must change, differently for two cables at least), and the payload
and damping only where the cable is soft enough for m g L / k and c de/dt / k to show in the
deflection (``Estimate.payload_sd`` says how well the samples determine the payload).

While the links accelerate the cables carry their inertia too: with ``inertia`` (the default) the
load is the generalised force the chain needs, s_i (M(phi) phi'' + h(phi, phi'))_i + g |cos phi_i|
(a_i + m L), from the measured link speeds and their backward difference, which is linear in 1/k and
m/k as well (the payload's part of M and h is m L^2 cos(phi_i - phi_j) and m L^2 sin(phi_i - phi_j)
phi_j'^2): without it the deflection of a soft cable swinging its links is read as payload (0.52 kg
of none within 2 s on the SoftCable preset, k = 50 N m/rad, measured).

Samples are weighted down where the law above does not hold: a cable barely loaded (its link
standing near vertical, where it may cross its deadband), a joint at its stop (the stop carries
part of the load), a link accelerating hard (the acceleration is a backward difference, half a step
late).

It reads only the measured state (``info``'s pulley, link and joint angles and joint speeds, the
same entries as the observation's) and the geometry of the prior ``ArmParams``: never the env's
parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cdra_gym.physics import ArmParams
from cdra_gym.physics.chain import Chain

ESTIMATED_FIELDS = ("backlash", "cable_stiffness", "cable_damping", "payload_mass")
"""The ArmParams fields the estimator identifies; an adaptive agent never reads them from the env."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of ``CableEstimator`` (units: rad, s, kg, N m)."""

    memory: float = 10.0
    """Time constant of the exponential forgetting, s (older samples weigh exp(-age / memory))."""
    prior_backlash_sd: float = 1.0
    """Prior standard deviation of each half backlash, rad (wide: the first sample sets it)."""
    backlash_spread: float = 1e-5
    """Prior standard deviation of a cable's half backlash about the cables' mean, rad. The three
    cables' take-ups differ by their loads' stretch (links outboard carry less), which identifies 1/k
    and m/k from a single pose if their backlashes are alike; in the quasi-static tracking of the
    paper tasks the loads vary by a few percent only, too little to identify them otherwise
    (measured). A cable whose backlash differs by much more than this shows in its own estimate
    only once the data outweigh the prior, and meanwhile biases the stiffness and the payload."""
    prior_compliance_sd: float = 3e-3
    """Prior standard deviation of 1/k, rad/(N m) (covers k from 300 N m/rad up)."""
    prior_payload_compliance_sd: float = 1e-3
    """Prior standard deviation of m/k, kg rad/(N m)."""
    prior_damping_ratio_sd: float = 1.0
    """Prior standard deviation of c/k, s. It covers the Randomized world's box (c/k from 1e-4 to
    1 s): with 0.05 s, the soft, heavily damped corner's 1 s stayed at a quarter of itself and the
    payload took the misfit (0.31 kg off at 5 s of the rhombus against 0.045 with 1 s, measured)."""
    noise: float = 1e-3
    """Standard deviation of a sample's misfit to the law (rad): what the prior is weighed against."""
    settle_steps: int = 0
    """Steps after reset left out of the regression while the arm settles onto its cables (it starts
    on the deadband's edge, unstretched); meanwhile the half backlash is the measured take-up less
    the prior's stretch. 0 by default: 20 (and a noise of 3e-5 rad) was measured to let the
    estimate jump between a stiff and a soft cable when the regression started, and the NN-MPC on
    it lose the rhombus in the Randomized world (0.12 m^2 against 2e-5)."""
    min_load: float = 0.05
    """Gravity torque (N m) below which a cable's sample weighs nothing (its link near vertical)."""
    accel_scale: float = 20.0
    """Link acceleration (rad/s^2) at which a sample weighs half (the law's acceleration is a
    backward difference, half a step late)."""
    rate_scale: float = 0.005
    """Rate of the take-up (rad/s) at which a sample weighs half: the law leaves the cable's own
    dynamics out, and while the link sags onto a cable or rings on it they dominate (a quasi-static
    stretch changes at about 1e-3 rad/s). The first sample, whose rate is unknown, weighs 1e-2."""
    stop_margin: float = 0.01
    """A joint within this of its limit (rad) counts as on its stop: its links' samples weigh nothing."""
    payload_max: float = 2.0
    """Largest payload reported, kg (the ratio (m/k)/(1/k) is clipped to [0, payload_max])."""
    stiffness_range: tuple[float, float] = (10.0, 1e7)
    """Range of the reported stiffness, N m/rad."""
    inertia: bool = True
    """Whether the law's load includes the links' and the payload's inertia (the module docstring);
    False: the static balance alone."""

    def __post_init__(self) -> None:
        for name in (
            "memory",
            "prior_backlash_sd",
            "backlash_spread",
            "prior_compliance_sd",
            "prior_payload_compliance_sd",
            "prior_damping_ratio_sd",
            "accel_scale",
            "payload_max",
            "noise",
            "rate_scale",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"EstimatorConfig.{name} must be finite and > 0, got {v!r}")
        if isinstance(self.settle_steps, bool) or not isinstance(self.settle_steps, int) or self.settle_steps < 0:
            raise ValueError(f"EstimatorConfig.settle_steps must be an int >= 0, got {self.settle_steps!r}")
        for name in ("min_load", "stop_margin"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"EstimatorConfig.{name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class Estimate:
    """One estimate of the plant: per-cable half backlash and the shared cable and payload."""

    half_backlash: np.ndarray
    """(3,) half the deadband of cables C, B, A, rad."""
    cable_stiffness: float
    """N m/rad."""
    cable_damping: float
    """N m s/rad."""
    payload_mass: float
    """kg."""
    compliance: float
    """1/k as fitted (before clipping), rad/(N m)."""
    payload_compliance: float
    """m/k as fitted, kg rad/(N m)."""
    payload_sd: float = math.inf
    """Posterior standard deviation of the payload, kg: how well the samples so far determine it
    against ``EstimatorConfig.noise`` (from the regression's information matrix, to first order in
    m = (m/k) / (1/k)). Where it stays large the motion has not excited the payload (a stiff
    cable's stretch under it is below the misfit), and the estimate is the prior's pull, not a
    measurement."""

    @property
    def backlash(self) -> np.ndarray:
        """(3,) each cable's deadband width, rad."""
        return 2.0 * self.half_backlash

    def params(self, prior: ArmParams) -> ArmParams:
        """``prior`` with the estimated fields replaced (the backlash: the mean over the cables)."""
        return prior.replace(
            backlash=float(np.clip(np.mean(self.backlash), 0.0, 2 * prior.pulley_range - 1e-6)),
            cable_stiffness=float(self.cable_stiffness),
            cable_damping=float(max(self.cable_damping, 1e-6)),
            payload_mass=float(self.payload_mass),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "backlash": [float(b) for b in self.backlash],
            "cable_stiffness": float(self.cable_stiffness),
            "cable_damping": float(self.cable_damping),
            "payload_mass": float(self.payload_mass),
            "payload_sd": float(self.payload_sd),
        }


class CableEstimator:
    """Per-cable backlash, cable stiffness and damping and the payload, from the measured state.

    Args:
        prior: the plant assumed before any measurement: its geometry (link length and mass,
            gravity, joint limit, control step) is taken as known; its backlash, stiffness, damping
            and payload are the prior means.
        config: ``EstimatorConfig``.

    ``reset()`` at the start of an episode, then ``update(info)`` every step; ``estimate`` is the
    latest ``Estimate`` and ``history`` the estimates step by step.
    """

    n_theta = 6

    def __init__(self, prior: ArmParams, config: EstimatorConfig | None = None) -> None:
        self.prior = prior
        self.config = cfg = config or EstimatorConfig()
        p = prior
        self._links = Chain.of_arm(p.replace(payload_mass=0.0))  # the links alone: M, h and levers a_i
        self._lever = self._links.levers
        self._forget = math.exp(-p.control_dt / cfg.memory)
        k0 = p.cable_stiffness
        self._theta0 = np.array(
            [p.backlash / 2] * 3 + [1.0 / k0, p.payload_mass / k0, p.cable_damping / k0],
        )
        sd = np.array(
            [cfg.prior_backlash_sd] * 3
            + [cfg.prior_compliance_sd, cfg.prior_payload_compliance_sd, cfg.prior_damping_ratio_sd]
        )
        self._r0 = np.diag(1.0 / sd**2)
        centre = np.eye(3) - np.ones((3, 3)) / 3  # deviations of the half backlashes from their mean
        self._r0[:3, :3] += centre / cfg.backlash_spread**2
        self.reset()

    def reset(self) -> None:
        """Forget every measurement (a new episode: a new plant)."""
        self._r = np.zeros((self.n_theta, self.n_theta))
        self._b = np.zeros(self.n_theta)
        self.theta = self._theta0.copy()
        self._cov = np.linalg.inv(self._r0)  # posterior covariance of theta (the prior's, until data come)
        self._prev: tuple[np.ndarray, np.ndarray] | None = None  # (e, link speeds) of the last step
        self._steps = 0
        self.history: list[Estimate] = []
        self.estimate = self._make_estimate()

    # ------------------------------------------------------------------ update
    def update(self, info: dict[str, Any]) -> Estimate:
        """Take in one step's measurement (``info``'s ``pulley_angles``, ``link_angles``,
        ``joint_angles``, ``joint_velocities``); return the new estimate."""
        p, cfg = self.prior, self.config
        q = np.asarray(info["joint_angles"], float)
        u = np.asarray(info["pulley_angles"], float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(u))):
            raise ValueError(
                "the cable estimator needs measured joint and pulley angles; this plant does not report them"
            )
        phi = np.cumsum(q)
        w = np.cumsum(np.asarray(info["joint_velocities"], float))
        c = np.cos(phi)
        side = np.where(c >= 0, 1.0, -1.0)  # gravity_torques < 0 where cos > 0: the weight pulls down
        e = side * (u - phi)  # the loaded side's take-up: h + stretch
        load = p.gravity * np.abs(c)  # |tau_i| per unit lever
        dt = p.control_dt
        first = self._prev is None
        if first:
            de = np.zeros(3)
            acc = np.zeros(3)
        else:
            e_prev, w_prev = self._prev
            de = (e - e_prev) / dt
            acc = (w - w_prev) / dt
        self._prev = (e, w)
        x = np.zeros((3, self.n_theta))
        x[np.arange(3), np.arange(3)] = 1.0
        x[:, 3] = load * self._lever
        x[:, 4] = load * p.link_length
        x[:, 5] = -de
        if cfg.inertia and not first:
            links = self._links
            x[:, 3] += side * (links.mass_matrix(phi) @ acc + links.centripetal(phi, w))
            d = phi[:, None] - phi[None, :]
            x[:, 4] += side * p.link_length**2 * (np.cos(d) @ acc + np.sin(d) @ (w * w))
        lever_total = x[:, 3] + self.estimate.payload_mass * x[:, 4]  # the loaded side's torque, N m
        weight = np.where(lever_total > cfg.min_load, 1.0, 0.0)
        weight = weight / (1.0 + (acc / cfg.accel_scale) ** 2) / (1.0 + (de / cfg.rate_scale) ** 2)
        if first:
            weight = weight * 1e-2
        on_stop = np.abs(q) > p.joint_limit - cfg.stop_margin
        # a joint on its stop takes load off the cables of its own link and every link inboard
        blocked = np.flip(np.cumsum(np.flip(on_stop))) > 0
        weight = np.where(blocked, 0.0, weight) / cfg.noise**2
        self._steps += 1
        if self._steps <= cfg.settle_steps:
            # the take-up measured now, less the prior's stretch: the half backlash until the regression starts
            th = self._theta0
            self.theta = th.copy()
            self.theta[:3] = e - load * (self._lever * th[3] + p.link_length * th[4])
        else:
            lam = self._forget
            self._r = lam * self._r + (x.T * weight) @ x
            self._b = lam * self._b + (x.T * weight) @ e
            # posterior mean with the prior as a constant pseudo-measurement (no wind-up)
            a = self._r + self._r0
            self.theta = self._solve(a, self._b + self._r0 @ self._theta0)
            self._cov = np.linalg.inv(a)
        self.estimate = self._make_estimate()
        self.history.append(self.estimate)
        return self.estimate

    def _solve(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """argmin of the quadratic 0.5 t'At - b't with 1/k within ``stiffness_range``, m/k within
        [0, payload_max / k] and c/k >= 0: the unconstrained solution, then, for the bounds it
        violates, those entries fixed at their bounds and the rest solved again (closed-loop data
        can tilt an unexcited direction past a physical bound, and the half backlash would follow)."""
        cfg = self.config
        lo, hi = cfg.stiffness_range
        theta = np.linalg.solve(a, b)
        fixed: dict[int, float] = {}
        for _ in range(3):
            alpha = _clip(float(theta[3]), 1.0 / hi, 1.0 / lo)
            bounds = {3: (1.0 / hi, 1.0 / lo), 4: (0.0, cfg.payload_max * alpha), 5: (0.0, math.inf)}
            new = {i: _clip(float(theta[i]), *bnd) for i, bnd in bounds.items() if not bnd[0] <= theta[i] <= bnd[1]}
            if not new:
                break
            fixed.update(new)
            free = [i for i in range(self.n_theta) if i not in fixed]
            idx = list(fixed)
            vals = np.array([fixed[i] for i in idx])
            theta = theta.copy()
            theta[idx] = vals
            theta[free] = np.linalg.solve(a[np.ix_(free, free)], b[free] - a[np.ix_(free, idx)] @ vals)
        return theta

    def _make_estimate(self) -> Estimate:
        cfg = self.config
        th = self.theta
        lo, hi = cfg.stiffness_range
        alpha = _clip(float(th[3]), 1.0 / hi, 1.0 / lo)
        m = float(th[4]) / alpha
        cov = self._cov
        var = cov[4, 4] - 2.0 * m * cov[3, 4] + m * m * cov[3, 3]  # of (m/k - m 1/k), whose change is k dm
        return Estimate(
            half_backlash=np.maximum(th[:3], 0.0),
            cable_stiffness=1.0 / alpha,
            cable_damping=max(float(th[5]), 0.0) / alpha,
            payload_mass=_clip(float(th[4]) / alpha, 0.0, cfg.payload_max),
            compliance=float(th[3]),
            payload_compliance=float(th[4]),
            payload_sd=math.sqrt(max(var, 0.0)) / alpha,
        )

    # ------------------------------------------------------------------ reporting
    def stretch(self, q: np.ndarray) -> np.ndarray:
        """The estimated take-up s_i delta_i (rad) each pulley needs past its link to hold the
        joints ``q`` (rad) statically: h_i + |tau_i| / k."""
        p = self.prior
        phi = np.cumsum(np.asarray(q, float))
        load = p.gravity * np.abs(np.cos(phi))
        th = self.theta
        return np.maximum(th[:3], 0.0) + load * (self._lever * max(th[3], 0.0) + p.link_length * max(th[4], 0.0))


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip for one float, without numpy's per-call cost (the estimator runs every 5 ms step)."""
    return lo if x < lo else hi if x > hi else x
