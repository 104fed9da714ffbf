"""Classical baselines that need no learning: inverse kinematics with a PI loop, and a floor.

``IKPIAgent`` inverts the nominal geometry (``cdra_gym.physics.inverse_kinematics`` at the start,
then damped least squares warm-started along the path), corrects it by a PI loop on the measured
end-effector error, turns the joint angles into pulley angles
with the backlash taken up against gravity (``holding_pulley_angles``) and moves the pulleys there
within the rate limit. ``HoldAgent`` keeps the pulleys where they start: the score of doing nothing.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from cdra_gym.physics import ArmParams, forward_kinematics, holding_pulley_angles, inverse_kinematics, jacobian


def _unwrapped_cdra(env: gym.Env):
    base = env.unwrapped
    for attr in ("reference", "action_mode", "base_params", "action_for"):
        if not hasattr(base, attr):
            raise TypeError(f"{type(base).__name__} is not a CDRA env (no {attr!r}); these agents need CDRAEnv")
    return base


class IKPIAgent:
    """Inverse kinematics of the nominal geometry plus a PI loop on the end-effector error.

    Every step t, with e_t = r_t - ee_t the measured error (m) and E_t its integral (m s):

        q_ff = IK(r_{t+1}), damped least squares from the last solution  (rad)
        c    = kp * e_t + ki * E_t                                        (m)
        q    = q_ff + J^T (J J^T + damping^2 I)^-1 c,  J = d ee/dq at q_ff (rad, within the limits)
        u    = holding_pulley_angles(q)            (rad: backlash taken up against gravity)

    and the pulleys move towards u by at most ``max_rate`` times the env's rate limit per step:
    the action is ``env.action_for(pulley + that move)``, the env's inverse of its action map, so
    the agent acts in every action mode (in "acceleration" mode the one-step inverse is exact while
    the pulleys' acceleration stays within accel_limit, as it does along a smooth reference). The integral is clamped to ``integral_limit`` and frozen while a pulley is at
    its rate limit (anti-windup).

    The gains are small on purpose: with gravity keeping the cables loaded the feedforward
    (IK + holding angles) already tracks to a fraction of a mm away from the start, and the
    transient error at the start of the paper tasks comes from links swinging inside the
    backlash deadband, which a larger loop gain chases and amplifies. When the gains were chosen
    (paper tasks, nominal and with a 50 g payload) these made the MSE 5-15% worse than the
    feedforward alone, and larger ones worse still; the loop is kept, small, for offsets the
    nominal model does not predict.

    Args:
        kp: proportional gain on the end-effector error (dimensionless, m of target per m of error).
        ki: integral gain (1/s).
        integral_limit: bound on each coordinate of ki * E_t, in m.
        damping: damped-least-squares damping of the correction, in m (keeps it bounded near
            the stretched, singular pose).
        max_rate: fraction (0, 1] of the pulley rate limit the agent may use per step.
        params: the geometry to invert (default: the env's configured ``ArmParams``, without any
            per-reset randomisation: the nominal model).
    """

    name = "ik-pi"

    def __init__(
        self,
        kp: float = 0.05,
        ki: float = 0.5,
        integral_limit: float = 0.05,
        damping: float = 0.1,
        max_rate: float = 1.0,
        params: ArmParams | None = None,
    ) -> None:
        for label, value in (("kp", kp), ("ki", ki), ("integral_limit", integral_limit), ("damping", damping)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{label} must be finite and >= 0, got {value!r}")
        if not (0 < max_rate <= 1):
            raise ValueError(f"max_rate must be in (0, 1], got {max_rate!r}")
        self.kp = float(kp)
        self.ki = float(ki)
        self.integral_limit = float(integral_limit)
        self.max_rate = float(max_rate)
        self.damping = float(damping)
        self._fixed_params = params
        self._env = None

    def reset(self, env: gym.Env) -> None:
        """Read the reference, action mode and nominal params of the (unwrapped) env."""
        base = _unwrapped_cdra(env)
        self._env = base
        self.params = self._fixed_params or base.base_params
        self._integral = np.zeros(2)
        self._saturated = False
        self._q = inverse_kinematics(base.reference[0], self.params)

    def take_over(self, env: gym.Env, joint_angles: np.ndarray) -> None:
        """Reset for ``env`` mid-episode, from the joint angles (rad) the arm is at: the hand-over from
        another controller (the IK continues from that pose, the integral starts at 0)."""
        self.reset(env)
        lim = self.params.joint_limit
        self._q = np.clip(np.asarray(joint_angles, dtype=float), -lim, lim)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The pulley action (env units) for this step; needs info's ee_pos, pulley_angles, step."""
        if self._env is None:
            raise RuntimeError("call reset(env) before act()")
        p = self.params
        ref = self._env.reference
        t = int(info["step"])
        err = ref[min(t, len(ref) - 1)] - np.asarray(info["ee_pos"], dtype=float)
        if self.ki > 0 and not self._saturated:
            # conditional integration: no windup while the pulleys run at their rate limit
            bound = self.integral_limit / self.ki
            self._integral = np.clip(self._integral + err * p.control_dt, -bound, bound)
        self._q = self._solve_ik(ref[min(t + 1, len(ref) - 1)])
        # the PI correction enters through damped least squares, well-posed at the stretched
        # (singular) home pose where a Cartesian target offset would leave the workspace
        jac = jacobian(self._q, p)
        correction = self.kp * err + self.ki * self._integral
        dq = jac.T @ np.linalg.solve(jac @ jac.T + self.damping**2 * np.eye(2), correction)
        q = np.clip(self._q + dq, -p.joint_limit, p.joint_limit)
        u = holding_pulley_angles(q, p)
        pulley = np.asarray(info["pulley_angles"], dtype=float)
        step = self.max_rate * p.pulley_rate_limit
        move = np.clip(u - pulley, -step, step)
        self._saturated = bool(np.any(np.abs(u - pulley) > step))
        return self._env.action_for(pulley + move)

    def _solve_ik(self, target: np.ndarray) -> np.ndarray:
        """Damped least squares warm-started at the last solution, within the joint limits; outside
        the workspace, the closest reach from there. Unlike ``inverse_kinematics`` (used at reset),
        it never restarts from another pose, so the arm cannot jump to a mirror-image branch."""
        p = self.params
        q = self._q.copy()
        lim = p.joint_limit
        for _ in range(50):
            e = target - forward_kinematics(q, p)
            if float(e @ e) < 1e-20:
                break
            jac = jacobian(q, p)
            q = np.clip(q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-3 * np.eye(2), e), -lim, lim)
        return q


class HoldAgent:
    """Holds every pulley where it is: ``env.action_for(pulley_angles)`` (rate mode: a = 0;
    position mode: a = pulley / range; acceleration mode: the speed brought to 0).

    The floor of the leaderboard: the arm stays at its start while the reference moves away.
    """

    name = "hold"

    def __init__(self) -> None:
        self._env = None

    def reset(self, env: gym.Env) -> None:
        self._env = _unwrapped_cdra(env)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if self._env is None:
            raise RuntimeError("call reset(env) before act()")
        return self._env.action_for(np.asarray(info["pulley_angles"], dtype=float))
