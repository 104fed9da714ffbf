"""Classical baselines that need no learning: inverse kinematics with a PI loop, the same inverse
kinematics behind an inverse deadband driven by the measured link angles, and a floor.

``IKPIAgent`` inverts the nominal geometry (damped least squares warm-started along the path from
the pose the env started the arm at), corrects it by a PI loop on the measured
end-effector error, turns the joint angles into pulley angles
with the backlash taken up against gravity (``holding_pulley_angles``) and moves the pulleys there
within the rate limit. ``BacklashAgent`` turns the same joint path into pulley motion that puts a
chosen edge of each cable's deadband against its link, from the measured link angles and speeds:
the law that tracks where no load keeps the cables taken up (``gravity=0``). ``HoldAgent`` keeps the pulleys where they start: the score of doing nothing.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from cdra_gym.physics import ArmParams, kinematics


def unwrapped_cdra(env: gym.Env) -> Any:
    """The CDRA env under any wrappers; TypeError naming the missing attribute for another env."""
    base = env.unwrapped
    for attr in ("reference", "action_mode", "base_params", "action_for", "start_joint_angles"):
        # on the class first: a property (start_joint_angles) refuses before reset
        if not (hasattr(type(base), attr) or hasattr(base, attr)):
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
        """Read the reference, action mode, nominal params and start pose of the (unwrapped) env,
        after its reset: the IK follows the path from the pose the arm is in (not from
        ``inverse_kinematics(reference[0])``, which may reach the first point on another branch:
        a random CDRA-Track-v0 reference then made the MSE 2.05e-2 instead of 6.4e-10)."""
        base = unwrapped_cdra(env)
        self._env = base
        self.params = self._fixed_params or base.base_params
        self._integral = np.zeros(2)
        self._saturated = False
        lim = self.params.joint_limit
        self._q = np.clip(base.start_joint_angles, -lim, lim)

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
        jac = kinematics.jacobian(self._q, p)
        correction = self.kp * err + self.ki * self._integral
        dq = jac.T @ np.linalg.solve(jac @ jac.T + self.damping**2 * np.eye(2), correction)
        q = np.clip(self._q + dq, -p.joint_limit, p.joint_limit)
        u = kinematics.holding_pulley_angles(q, p)
        pulley = np.asarray(info["pulley_angles"], dtype=float)
        step = self.max_rate * p.pulley_rate_limit
        move = np.clip(u - pulley, -step, step)
        self._saturated = bool(np.any(np.abs(u - pulley) > step))
        return self._env.action_for(pulley + move)

    def _solve_ik(self, target: np.ndarray) -> np.ndarray:
        return follow_ik(self._q, target, self.params)


def follow_ik(q: np.ndarray, target: np.ndarray, params: ArmParams) -> np.ndarray:
    """Joint angles (rad) that reach ``target`` (m): damped least squares warm-started at ``q``,
    within the joint limits; outside the workspace, the closest reach from there. Unlike
    ``inverse_kinematics``, it never restarts from another pose, so an arm that follows a path
    with it cannot jump to a mirror-image branch.

    Each of at most 50 iterations, with e the end-effector error and J = ``kinematics.jacobian``:
    q <- clip(q + J^T (J J^T + 1e-3 I)^-1 e, -joint_limit, joint_limit), until |e|^2 < 1e-20 m^2.
    Compiled (``_follow_ik``, numba), since the classical agents and the residual learner's base
    call it every step; its 2x2 solve is in closed form."""
    q = np.asarray(q, dtype=float)
    target = np.asarray(target, dtype=float)
    if q.shape != (3,) or target.shape != (2,):
        raise ValueError(f"follow_ik needs q of shape (3,) and target of shape (2,), got {q.shape} and {target.shape}")
    return _follow_ik(q, float(target[0]), float(target[1]), float(params.link_length), float(params.joint_limit))


@numba.njit(cache=True)
def _follow_ik(q: np.ndarray, tx: float, ty: float, length: float, lim: float) -> np.ndarray:
    q0, q1, q2 = q[0], q[1], q[2]
    for _ in range(50):
        p1 = q0 + q1  # absolute link angles (kinematics.absolute_angles)
        p2 = p1 + q2
        c0, c1, c2 = math.cos(q0), math.cos(p1), math.cos(p2)
        s0, s1, s2 = math.sin(q0), math.sin(p1), math.sin(p2)
        ex = tx - (length + length * (c0 + c1 + c2))  # target - chain.tip
        ey = ty - length * (s0 + s1 + s2)
        if ex * ex + ey * ey < 1e-20:
            break
        # chain.joint_jacobian: column j sums the tip Jacobian's columns of the links from j out
        a2, b2 = -length * s2, length * c2
        a1, b1 = a2 + -length * s1, b2 + length * c1
        a0, b0 = a1 + -length * s0, b1 + length * c0
        m00 = a0 * a0 + a1 * a1 + a2 * a2 + 1e-3  # J J^T + 1e-3 I
        m01 = a0 * b0 + a1 * b1 + a2 * b2
        m11 = b0 * b0 + b1 * b1 + b2 * b2 + 1e-3
        det = m00 * m11 - m01 * m01
        y0 = (m11 * ex - m01 * ey) / det
        y1 = (m00 * ey - m01 * ex) / det
        q0 = min(max(q0 + (a0 * y0 + b0 * y1), -lim), lim)
        q1 = min(max(q1 + (a1 * y0 + b1 * y1), -lim), lim)
        q2 = min(max(q2 + (a2 * y0 + b2 * y1), -lim), lim)
    out = np.empty(3)
    out[0], out[1], out[2] = q0, q1, q2
    return out


class JointPath:
    """The absolute link angles along a reference, from ``follow_ik`` started at ``start``,
    computed as far as they are asked for.

    Args:
        reference: (N, 2) end-effector points, m.
        params: the geometry to invert.
        start: the relative joint angles (rad) the path starts from: the pose the arm is in
            (``env.unwrapped.start_joint_angles``); None: ``inverse_kinematics`` of the first point,
            which may reach it on another branch than the arm's.
    """

    def __init__(self, reference: np.ndarray, params: ArmParams, start: np.ndarray | None = None) -> None:
        self.reference = np.asarray(reference, dtype=float)
        self.params = params
        if start is None:
            self._q = kinematics.inverse_kinematics(self.reference[0], params)
        else:
            lim = params.joint_limit
            self._q = follow_ik(np.clip(np.asarray(start, dtype=float), -lim, lim), self.reference[0], params)
        self._phi = [kinematics.absolute_angles(self._q)]

    def angles(self, k: int) -> np.ndarray:
        """phi at reference index k (clipped to the reference), rad."""
        k = min(max(int(k), 0), len(self.reference) - 1)
        while len(self._phi) <= k:
            self._q = follow_ik(self._q, self.reference[len(self._phi)], self.params)
            self._phi.append(kinematics.absolute_angles(self._q))
        return self._phi[k]

    def speeds(self, k: int) -> np.ndarray:
        """The central difference of the angles at k, rad/s."""
        return (self.angles(k + 1) - self.angles(k - 1)) / (2 * self.params.control_dt)


class InverseDeadband:
    """The inverse of the cables' deadband: pulley angles that put one edge of each deadband against
    its link and move that edge so the link follows a path of absolute link angles.

    A cable only pulls: with its deadband of width ``backlash`` it can push link i up (its lower
    edge, pulley angle u_i = phi_i + backlash/2: side s_i = +1) or down (upper edge, s_i = -1), never
    both. Under gravity the load keeps a link on one edge (``holding_pulley_angles``); with no load
    (``gravity=0``) a link coasts on inside the deadband as soon as its edge slows down, so the side
    has to follow the motion. Each call, with phi and w the measured absolute link angles and speeds
    and phi_ref, w_ref the path's next angles and speeds:

        w_des = w_ref + gain (phi_ref - phi)                              (rad/s, per link)
        side  = the load's side where |gravity torque| > load_threshold, else flipped when
                s (w - w_des) > speed_tolerance (the link runs ahead of where its edge can hold
                it back); a side changes only while the edge is in contact
        gap   = s (phi - edge),  edge = u - s h                            (rad, >= 0 off contact)
        edge' = phi + w dt - s landing gap   while gap > 2 contact_gap (closing in on the link),
                phi + w_des dt                otherwise (in contact: the link moves with its edge)
        u'    = edge' + s h

    An engaged stiff cable makes the link move with its edge, so the edge's speed on contact is the
    link's speed after it: the edge closes in by a fraction ``landing`` of the gap left each step,
    rather than striking the link at the pulley's rate limit. h, each cable's half backlash, starts at
    ``params.backlash / 2`` and is re-measured from the deflection u - phi, which never leaves +-h
    (plus the cable's stretch) and reaches it on the side that pulls: a deflection past the estimate
    raises it, a pulling cable sets it. So a plant with more or less play than ``params`` is followed.

    Args:
        params: the nominal plant (backlash, gravity torques, control_dt).
        gain: link-angle feedback on the edge speed, in 1/s.
        speed_tolerance: link speed past the desired one (rad/s) that makes a cable change sides.
        landing: fraction in [0, 1) of the gap to the link left after each step of an approach.
        contact_gap: gap (rad) within which an edge counts as in contact.
        load_threshold: gravity torque on a link (N m) above which its side is the load's.
    """

    def __init__(
        self,
        params: ArmParams,
        gain: float = 10.0,
        speed_tolerance: float = 0.1,
        landing: float = 0.1,
        contact_gap: float = 0.001,
        load_threshold: float = 0.01,
    ) -> None:
        for label, value in (
            ("gain", gain),
            ("speed_tolerance", speed_tolerance),
            ("contact_gap", contact_gap),
            ("load_threshold", load_threshold),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{label} must be finite and >= 0, got {value!r}")
        if not (0 <= landing < 1):
            raise ValueError(f"landing must be in [0, 1), got {landing!r}")
        self.params = params
        self.gain = float(gain)
        self.speed_tolerance = float(speed_tolerance)
        self.landing = float(landing)
        self.contact_gap = float(contact_gap)
        self.load_threshold = float(load_threshold)
        self.reset()

    def reset(self) -> None:
        """Forget the sides and the measured backlash (a new episode)."""
        self.side: np.ndarray | None = None
        self.half = np.full(3, self.params.backlash / 2)

    def start_at_rest(self, joint_angles: np.ndarray, pulley_angles: np.ndarray) -> None:
        """Take each loaded cable's half backlash from the deflection of an arm at rest on its
        cables, as the envs start it (on the loaded edge of each deadband, unstretched): before the
        first step no cable has pulled yet, and ``params.backlash / 2`` of a plant with less play
        would put every edge far past its link (a pulley step at its rate limit). A link that
        gravity does not load keeps ``params``' value."""
        q = np.asarray(joint_angles, dtype=float)
        deflection = np.abs(np.asarray(pulley_angles, dtype=float) - kinematics.absolute_angles(q))
        loaded = np.abs(kinematics.gravity_torques(q, self.params)) > self.load_threshold
        self.half = np.where(loaded, deflection, self.half)

    def command(
        self,
        joint_angles: np.ndarray,
        joint_velocities: np.ndarray,
        pulley_angles: np.ndarray,
        cable_tension: np.ndarray,
        phi_ref: np.ndarray,
        w_ref: np.ndarray,
    ) -> np.ndarray:
        """The pulley angles (rad) to move to this step, from the measured state (relative joint
        angles and speeds, pulley angles, signed cable tensions: ``ArmState``'s fields) and the
        path's next absolute link angles phi_ref (rad) and speeds w_ref (rad/s)."""
        q = np.asarray(joint_angles, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(joint_velocities))):
            raise ValueError(
                "the inverse deadband needs measured link angles and speeds; this plant does not model them"
            )
        p = self.params
        phi = kinematics.absolute_angles(q)
        w = kinematics.absolute_angles(joint_velocities)  # absolute link speeds: the same linear map
        u = np.asarray(pulley_angles, dtype=float)
        tension = np.asarray(cable_tension, dtype=float)
        if self.side is None:
            self.side = np.where(u - phi >= 0, 1.0, -1.0)
        s = self.side
        deflection = s * (u - phi)
        pulling = (np.sign(tension) == s) & (tension != 0)
        self.half = np.where(pulling, np.maximum(deflection, 0.0), np.maximum(self.half, deflection))
        w_des = np.asarray(w_ref, dtype=float) + self.gain * (np.asarray(phi_ref, dtype=float) - phi)

        new = np.where(s * (w - w_des) > self.speed_tolerance, -s, s)
        load = kinematics.gravity_torques(q, p)
        new = np.where(np.abs(load) > self.load_threshold, np.where(load > 0, -1.0, 1.0), new)
        # a cable changes sides only once its edge is in contact (an approach runs to its end)
        in_contact = s * (phi - (u - s * self.half)) <= 2 * self.contact_gap
        self.side = s = np.where(in_contact, new, s)

        gap = s * (phi - (u - s * self.half))
        approach = phi + w * p.control_dt - s * self.landing * gap
        edge = np.where(gap > 2 * self.contact_gap, approach, phi + w_des * p.control_dt)
        return edge + s * self.half


class BrakingServo:
    """Pulley accelerations (the ``acceleration`` mode's actions) that move each pulley to the
    angle a controller plans for the next step without running past it.

    The env's one-step inverse (``env.action_for``) asks for the acceleration that lands a pulley
    on its target in one step: exact while that stays within ``accel_limit``, but it never brakes
    ahead, so a target that jumps (an inverse deadband changing sides moves a pulley by the
    backlash, 60 degrees in the paper's arm) is overshot and the links run into their stops. Each
    step, with u and v the pulley angles and speeds, u' the target, A = accel_limit and dt the
    control period:

        v_ff' = v_ff + clip((u' - u'_prev) / dt - v_ff, +-A dt)    (rad/s: the target's speed,
                                                                      followed within the limit)
        g     = u' - (u + v_ff' dt)                                 (rad: the gap left to close)
        v_des = v_ff' + sign(g) min(|g| / dt, sqrt(2 reserve A |g|))
        step  = u + v_des dt                                        (rad)

    and the action is ``env.action_for(step)``, (v_des - v) / (A dt) clipped to [-1, 1]. Where a
    gap is closed within one step (|g| <= 2 reserve A dt^2) ``step`` is u' itself, the one-step
    inverse; a larger gap is closed along the braking curve of ``reserve`` times the limit, which
    leaves the rest of it for the target's own acceleration. ``reserve`` 0.5 was set before any
    measurement, as the margin; on the board's tasks 1.0 was also looked at (heldout-softcable
    4.7e-2 against 5.6e-3 m^2, rhombus-horizontal 0.35 against 0.061, the rest within 30%), not
    chosen on them.

    Args:
        accel_limit: the env's pulley acceleration limit A (rad/s^2).
        dt: the control period (s).
        reserve: the fraction (0, 1] of A the braking curve is drawn for.
    """

    def __init__(self, accel_limit: float, dt: float, reserve: float = 0.5) -> None:
        for label, value in (("accel_limit", accel_limit), ("dt", dt)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be finite and > 0, got {value!r}")
        if not (math.isfinite(reserve) and 0 < reserve <= 1):
            raise ValueError(f"reserve must be in (0, 1], got {reserve!r}")
        self.accel_limit = float(accel_limit)
        self.dt = float(dt)
        self.reserve = float(reserve)
        self.reset()

    def reset(self) -> None:
        """Forget the target's speed (a new episode)."""
        self._previous: np.ndarray | None = None
        self._speed = np.zeros(3)

    def step(self, target: np.ndarray, pulley_angles: np.ndarray) -> np.ndarray:
        """The pulley angles (rad) to ask the env's one-step inverse for, towards ``target`` (rad)
        from the pulleys' angles (rad)."""
        target = np.asarray(target, dtype=float)
        u = np.asarray(pulley_angles, dtype=float)
        a_dt = self.accel_limit * self.dt
        previous = u if self._previous is None else self._previous
        self._speed = self._speed + np.clip((target - previous) / self.dt - self._speed, -a_dt, a_dt)
        self._previous = target
        gap = target - (u + self._speed * self.dt)
        close = np.minimum(np.abs(gap) / self.dt, np.sqrt(2 * self.reserve * self.accel_limit * np.abs(gap)))
        return u + (self._speed + np.sign(gap) * close) * self.dt


class BacklashAgent:
    """Inverse kinematics behind an inverse deadband (``InverseDeadband``): the joint path of
    ``follow_ik`` along the reference, phi_ref, with its central difference as w_ref, realised by
    pulleys that put one edge of each cable's deadband against its link, from the measured link
    angles and speeds (``info``: a plant that measures them, not a surrogate). The pulley angles reach
    the env through ``env.action_for`` (the rate limit) in the ``rate`` and ``position`` modes, and
    through a ``BrakingServo`` in ``acceleration`` mode (whose one-step inverse overshoots the
    inverse deadband's jumps). The law that tracks where no load keeps the cables taken up
    (``gravity=0``); the keyword arguments are ``InverseDeadband``'s.

    Args:
        params: the geometry to invert (default: the env's configured ``ArmParams``, without any
            per-reset randomisation: the nominal model).
        action_mode: the env action mode the agent asks to be scored in (``action_mode``, read by
            ``cdra_gym.evaluation.env_kwargs_of``); None: none named, so rate mode on the board,
            and any mode as a residual learner's base. ``ik-bc-accel`` is ik-bc in
            ``acceleration``, the residual learner's MDP: residual-sac's base as it acts there.
    """

    name = "ik-bc"

    def __init__(self, params: ArmParams | None = None, action_mode: str | None = None, **law: float) -> None:
        InverseDeadband(params or ArmParams(), **law)  # the settings are checked here, at construction
        if action_mode is not None:
            from cdra_gym.envs.cdra_env import ACTION_MODES

            if action_mode not in ACTION_MODES:
                raise ValueError(f"action_mode must be one of {ACTION_MODES} or None, got {action_mode!r}")
            self.action_mode = action_mode
        self._law_settings = law
        self._fixed_params = params
        self._env = None

    def reset(self, env: gym.Env) -> None:
        """Read the reference, action mode and nominal params of the (unwrapped) env."""
        base = unwrapped_cdra(env)
        self._env = base
        self.params = self._fixed_params or base.base_params
        self.law = InverseDeadband(self.params, **self._law_settings)
        self.path = JointPath(base.reference, self.params, start=base.start_joint_angles)
        self.servo = (
            BrakingServo(base.accel_limit, self.params.control_dt) if base.action_mode == "acceleration" else None
        )

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The pulley action (env units) for this step; needs info's joint_angles, joint_velocities,
        pulley_angles, cable_tension and step."""
        if self._env is None:
            raise RuntimeError("call reset(env) before act()")
        k = int(info["step"]) + 1
        if self.law.side is None:
            self.law.start_at_rest(info["joint_angles"], info["pulley_angles"])
        u = self.law.command(
            info["joint_angles"],
            info["joint_velocities"],
            info["pulley_angles"],
            info["cable_tension"],
            self.path.angles(k),
            self.path.speeds(k),
        )
        if self.servo is not None:
            u = self.servo.step(u, info["pulley_angles"])
        return self._env.action_for(u)


def make_ik_bc_accel(params: ArmParams | None = None, **law: float) -> BacklashAgent:
    """``ik-bc`` scored in the ``acceleration`` action mode: the base of the residual learner
    (``residual-sac``) as it acts in the RL track's MDP, the row a residual's correction is judged
    against."""
    agent = BacklashAgent(params, action_mode="acceleration", **law)
    agent.name = "ik-bc-accel"
    return agent


class HoldAgent:
    """Holds every pulley where it is: ``env.action_for(pulley_angles)`` (rate mode: a = 0;
    position mode: a = pulley / range; acceleration mode: the speed brought to 0).

    The floor of the leaderboard: the arm stays at its start while the reference moves away.
    """

    name = "hold"

    def __init__(self) -> None:
        self._env = None

    def reset(self, env: gym.Env) -> None:
        self._env = unwrapped_cdra(env)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if self._env is None:
            raise RuntimeError("call reset(env) before act()")
        return self._env.action_for(np.asarray(info["pulley_angles"], dtype=float))
