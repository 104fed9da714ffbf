"""The surrogate as the plant: the paper's Fig. 8, where the network itself is controlled.

``SurrogatePlant`` has ArmSim's ``reset``/``step``/``state`` contract (``cdra_gym.physics.Plant``):
the pulleys move as ``cdra_gym.physics.realised_pulley_angles`` says and the end effector comes from
the network. ``surrogate_env`` is a CDRAEnv that drives it (its ``plant`` argument), so it has the
CDRA envs' action modes, observation, reward, reference, ``reference_window``, ``action_for`` and
info keys, and the same agent and evaluation loop run on it. States the network does not model (joint angles and
speeds, link angles, cable tensions) are NaN in the ArmState and in ``info``, and 0 in the
observation; its safety flags (``joint_on_stop``, ``cable_slack``, ``cable_at_slip``) are False.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from cdra_gym.envs.cdra_env import CDRAEnv
from cdra_gym.physics import ArmParams, ArmState, forward_kinematics, holding_pulley_angles, pulley_move

_FIXED_POINT_ITERATIONS = 200
"""NARX iterations at the start inputs that bring a dynamic surrogate to rest."""


class SurrogatePlant:
    """A surrogate network behind ArmSim's contract.

    Args:
        surrogate: static (y = f(u)) or dynamic (NARX, fed its own outputs) surrogate.
        params: ArmParams for the pulleys' range and rate limit and the control step.
        joint_angles: start pose in rad (default: home), used only for the start pulley angles
            and the first guess of a dynamic surrogate's rest output.
        pulley_angles: start pulley angles in rad (default: those that hold the pose).
        joint_velocities: accepted for the contract; the network starts at rest.
    """

    def __init__(
        self,
        surrogate: Any,
        params: ArmParams | None = None,
        joint_angles: np.ndarray | None = None,
        pulley_angles: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
    ) -> None:
        if getattr(surrogate, "kind", None) not in ("static", "dynamic"):
            raise ValueError("surrogate must have kind 'static' or 'dynamic'")
        self.surrogate = surrogate
        self.params = params or ArmParams()
        self.reset(joint_angles, pulley_angles, joint_velocities)

    def reset(
        self,
        joint_angles: np.ndarray | None = None,
        pulley_angles: np.ndarray | None = None,
        joint_velocities: np.ndarray | None = None,
    ) -> ArmState:
        """Put the pulleys at ``pulley_angles`` (clipped to the range) and the network at rest there."""
        p = self.params
        q = np.zeros(3) if joint_angles is None else np.asarray(joint_angles, float)
        u = holding_pulley_angles(q, p) if pulley_angles is None else np.asarray(pulley_angles, float)
        self._u = np.clip(u, -p.pulley_range, p.pulley_range)
        self._speed = np.zeros(3)
        self._steps = 0
        if self.surrogate.kind == "static":
            self._y = np.asarray(self.surrogate.predict(self._u), float)
        else:
            na, nb = int(self.surrogate.na), int(self.surrogate.nb)
            y = forward_kinematics(q, p)
            uh = np.tile(self._u, (nb, 1))
            for _ in range(_FIXED_POINT_ITERATIONS):
                y = np.asarray(self.surrogate.step(np.tile(y, (na, 1)), uh), float)
            self._y_hist = np.tile(y, (na, 1))
            self._u_hist = uh
            self._y = y
        return self.state()

    def step(self, pulley_targets: np.ndarray) -> ArmState:
        """Move the pulleys towards the targets (range and rate clipped) and evaluate the network."""
        p = self.params
        move = pulley_move(pulley_targets, self._u, p)
        self._u = self._u + move
        self._speed = move / p.control_dt
        if self.surrogate.kind == "static":
            self._y = np.asarray(self.surrogate.predict(self._u), float)
        else:
            self._u_hist = np.vstack([self._u_hist[1:], self._u])
            self._y = np.asarray(self.surrogate.step(self._y_hist, self._u_hist), float)
            self._y_hist = np.vstack([self._y_hist[1:], self._y])
        self._steps += 1
        if not np.all(np.isfinite(self._y)):
            raise FloatingPointError(f"the surrogate's output is not finite after {self._steps} steps: {self._y}")
        return self.state()

    def state(self) -> ArmState:
        """The current state as fresh arrays: NaN where the network has no output."""
        nan3 = np.full(3, np.nan)
        return ArmState(
            time=self._steps * self.params.control_dt,
            ee_pos=self._y.copy(),
            joint_angles=nan3.copy(),
            joint_velocities=nan3.copy(),
            link_angles=nan3.copy(),
            pulley_angles=self._u.copy(),
            pulley_velocities=self._speed.copy(),
            cable_tension=nan3.copy(),
        )


def _surrogate_plant(
    surrogate: Any, params: ArmParams, joint_angles: np.ndarray, pulley_angles: np.ndarray
) -> SurrogatePlant:
    return SurrogatePlant(surrogate, params, joint_angles=joint_angles, pulley_angles=pulley_angles)


def surrogate_env(
    surrogate: Any,
    reference: np.ndarray,
    params: ArmParams | None = None,
    action_mode: str = "rate",
    **kwargs: Any,
) -> CDRAEnv:
    """Track ``reference`` with a surrogate network as the plant: a CDRAEnv whose ``plant`` argument
    builds a SurrogatePlant on every reset (the reference need not lie in the arm's workspace: the
    surrogate reaches what its model reaches).

    Args:
        surrogate: static (y = f(u)) or dynamic (NARX, fed its own outputs) surrogate.
        reference: (N, 2) targets, m, one per 5 ms step.
        params: ArmParams for the pulleys' range and rate limit and the start pose.
        action_mode: "rate", "position" or "acceleration", as in the CDRA envs.
        **kwargs: any other CDRAEnv argument (accel_limit, preview_length, the reward weights...);
            no render modes.
    """
    if getattr(surrogate, "kind", None) not in ("static", "dynamic"):
        raise ValueError("surrogate must have kind 'static' or 'dynamic'")
    plant = functools.partial(_surrogate_plant, surrogate)
    return CDRAEnv(reference=reference, params=params, action_mode=action_mode, plant=plant, **kwargs)
