"""Residual RL: a policy that learns a correction on top of a base controller.

The env receives

    a = clip(a_base + scale * w * clip(c, -1, 1), low, high),   w = min(1, e / gate)

with ``a_base`` the base controller's action (an agent of ``agents.REGISTRY``, ``ik-bc`` by default:
it sees the env's raw observation and info, as in an evaluation), ``c`` the policy's action,
``low``, ``high`` the env's action bounds and w the correction's weight: e is the tracking error
the env reports (``info["tracking_error"]``, m) and ``gate`` the error (m) from which on the whole
correction applies (None: w = 1 always). Below it the correction fades with the error, so where
the base tracks, the policy's output, never exactly 0, cannot add more than a fraction e / gate of
it: on the quick board of git 05c6fe9 the ungated correction (scale 0.1) made the base 2-10x worse
on every task it tracks to a millimetre. ``residual_action`` is that sum, the one definition:
``ResidualAction`` (the Gymnasium wrapper a recipe names first in its ``env_wrapper``, so the base
sees what the env gives and the track's observation wrappers sit outside it) applies it in
training, ``ResidualAgent`` in an evaluation. Env, observation wrappers and reward are the RL
track's (``agents/rl/hyperparams/residual-sac.yml`` holds the recipes; ``scale`` is a field of
its wrapper entry).

Action mode: the base controllers turn the pulley angles they plan into an action with the env's
own inverse map (``env.action_for``), in whatever mode the env is in, so the residual runs in the
track's ``acceleration`` mode with no conversion of its own; ik-bc does so there through its
braking servo (``agents.classical.BrakingServo``: the one-step inverse alone overshot the inverse
deadband's jumps). ik-bc tracks better in acceleration than in ``rate`` mode, where the leaderboard
scores it, on the paper and Randomized tasks: measured with ``evaluate_task`` (MSE, m^2), rate /
acceleration: rhombus 5.4e-6 / 2.0e-7, circle 2.8e-8 / 2.8e-8, rhombus-randomized 3.6e-3 / 2.2e-7,
circle-randomized 3.7e-3 / 2.8e-8, heldout-randomized 1.6e-2 / 5.8e-7. Not everywhere: on the
training references (CDRA-Track-v0, 5 s at amplitude 1.0, seeds 0-3) its mean error is 2.4 / 305 /
15.8 / 7.3 mm against 2.3 / 3.6 / 4.2 / 1.3 mm in rate mode (seed 1 runs the links into their
stops), and in the Horizontal world 0.06-0.27 against 1e-5 m^2: the episodes with the most to
correct. A base that names another mode than the env's (``action_mode``) is refused.

Training: on the batched plant (``cdra_gym.envs.sb3.CDRAVecEnv``) inside ``VecResidualAction``,
which runs one base controller per arm in Python and steps the arms in one compiled call: arm i
sees what a ``ResidualAction`` over a single env seeded seed + i sees, bit for bit, so the policy
learnt is the one SB3's ``make_vec_env`` (a DummyVecEnv) of the wrapped env gives
(``tests/test_residual_rl.py``): a training of 400k steps took 185-200 s on the quick board of git
c1c9615, 230-290 s on the DummyVecEnv before.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.rl.common import RESIDUAL_WRAPPER
from cdra_gym.evaluation import Agent

DEFAULT_BASE = "ik-bc"
"""The base controller when none is named."""
DEFAULT_SCALE = 0.1
"""The correction scale when none is given (env action units at a policy action of 1)."""
DEFAULT_GATE = None
"""The gate when none is given: none (a recipe names its own; runs trained before the gate
existed have none)."""
BASE_ROWS = {"ik-bc": "ik-bc-accel"}
"""The leaderboard's row of each base controller as it acts under a residual policy, in the RL
track's acceleration mode (the ``ik-bc`` row runs in rate mode): the row a residual learner's
correction is judged against."""


def correction_weight(tracking_error: float, gate: float | None) -> float:
    """w = min(1, tracking_error / gate), 1 without a gate: the share of the policy's correction
    that reaches the env."""
    if gate is None:
        return 1.0
    return min(1.0, float(tracking_error) / gate)


def residual_action(
    base_action: np.ndarray,
    correction: np.ndarray,
    scale: float,
    space: gym.spaces.Box,
    weight: float = 1.0,
) -> np.ndarray:
    """``clip(base_action + scale * weight * clip(correction, -1, 1), space.low, space.high)`` as
    float32: the action the env receives from a residual policy (training and evaluation alike);
    ``weight`` is ``correction_weight`` of the step."""
    c = np.clip(np.asarray(correction, dtype=np.float32), -1.0, 1.0)
    a = np.asarray(base_action, dtype=np.float32) + np.float32(scale * weight) * c
    return np.clip(a, space.low, space.high).astype(np.float32)


def _check_scale(scale: Any) -> float:
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale < 0:
        raise ValueError(f"scale must be a finite number >= 0, got {scale!r}")
    return float(scale)


def _check_gate(gate: Any) -> float | None:
    if gate is None:
        return None
    if isinstance(gate, bool) or not isinstance(gate, (int, float)) or not math.isfinite(gate) or gate <= 0:
        raise ValueError(f"gate must be None or a finite number > 0 (m), got {gate!r}")
    return float(gate)


def _make_base(base: str | Agent, base_kwargs: dict[str, Any] | None) -> tuple[Agent, str]:
    """(the base agent, its name) for a registered name or an agent object."""
    if isinstance(base, str):
        import agents

        return agents.make(base, **(base_kwargs or {})), base
    if base_kwargs:
        raise ValueError("base_kwargs apply to a base given by name, not to an agent object")
    if not isinstance(base, Agent):
        raise TypeError(f"base must be an agent name or an object with reset(env) and act(obs, info), got {base!r}")
    return base, str(getattr(base, "name", type(base).__name__))


def _check_base_mode(base: Agent, name: str, env: gym.Env) -> None:
    """ValueError when the base (after its reset) names an action mode other than the env's."""
    mode = getattr(base, "action_mode", None)
    env_mode = getattr(env.unwrapped, "action_mode", None)
    if isinstance(mode, str) and env_mode is not None and mode != env_mode:
        raise ValueError(f"base {name!r} acts in action_mode {mode!r}, the env is in {env_mode!r}")


class ResidualAction(gym.Wrapper):
    """The env, acted on by a base controller plus ``scale`` times the policy's action
    (``residual_action``). The base is reset after every env reset and acts on the raw observation
    and info of the env it wraps; the policy's action space is [-1, 1] per pulley.

    Args:
        env: a CDRA env (innermost: the base reads its raw observation and ``info``).
        base: the base controller, a name of ``agents.REGISTRY`` or an agent object.
        scale: the correction at a policy action of 1, in env action units (finite, >= 0).
        base_kwargs: keyword arguments of ``agents.make(base, ...)`` (a base given by name only).
        gate: the tracking error (m, > 0) from which on the whole correction applies
            (``correction_weight``); None: always the whole.

    Raises:
        ValueError: a bad scale or gate, an env without a Box action space, or a base that names another
            action mode than the env's (at reset).
    """

    def __init__(
        self,
        env: gym.Env,
        base: str | Agent = DEFAULT_BASE,
        scale: float = DEFAULT_SCALE,
        base_kwargs: dict | None = None,
        gate: float | None = DEFAULT_GATE,
    ) -> None:
        super().__init__(env)
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ValueError(f"ResidualAction needs a Box action space, got {env.action_space!r}")
        self.scale = _check_scale(scale)
        self.gate = _check_gate(gate)
        self.base, self.base_name = _make_base(base, base_kwargs)
        shape = env.action_space.shape
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32)
        self._obs: np.ndarray | None = None
        self._info: dict[str, Any] | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.base.reset(self.env)
        _check_base_mode(self.base, self.base_name, self.env)
        self._obs, self._info = obs, info
        return obs, info

    def step(self, action: np.ndarray):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        weight = correction_weight(self._info["tracking_error"], self.gate)
        a = residual_action(self.base.act(self._obs, self._info), action, self.scale, self.env.action_space, weight)
        obs, reward, terminated, truncated, info = self.env.step(a)
        self._obs, self._info = obs, info
        return obs, reward, terminated, truncated, info


class ResidualAgent:
    """A correction policy on top of a base controller, behind the Agent interface: each step the
    env receives ``residual_action(base.act(obs, info), policy.act(obs, info), scale, space)``, as
    ``ResidualAction`` gives it in training.

    Args:
        policy: the correction policy (an agent: ``agents.rl.policy.SB3Agent`` for a trained one),
            whose actions are in [-1, 1].
        base: the base controller (a name of ``agents.REGISTRY``, or an agent).
        scale: as in ``ResidualAction``.
        name: the agent's name in tables.
        base_kwargs: as in ``ResidualAction``.
        gate: as in ``ResidualAction``.
    """

    def __init__(
        self,
        policy: Agent,
        base: str | Agent,
        scale: float,
        name: str = "residual",
        base_kwargs: dict[str, Any] | None = None,
        gate: float | None = DEFAULT_GATE,
    ) -> None:
        self.policy = policy
        self.base, self.base_name = _make_base(base, base_kwargs)
        self.scale = _check_scale(scale)
        self.gate = _check_gate(gate)
        self.name = name
        self._space: gym.spaces.Box | None = None
        for attr in ("action_kwargs", "action_mode", "training_steps", "training_wall_time_s"):
            if hasattr(policy, attr):  # the env the policy was trained in (cdra_gym.evaluation.env_kwargs_of)
                setattr(self, attr, getattr(policy, attr))

    def reset(self, env: gym.Env) -> None:
        """Reset the base, then the policy, for ``env`` (after its reset)."""
        self.base.reset(env)
        _check_base_mode(self.base, self.base_name, env)
        self.policy.reset(env)
        self._space = env.action_space

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        if self._space is None:
            raise RuntimeError("call reset(env) before act()")
        weight = correction_weight(info["tracking_error"], self.gate)
        return residual_action(self.base.act(obs, info), self.policy.act(obs, info), self.scale, self._space, weight)


def _vec_env_wrapper() -> type:
    from stable_baselines3.common.vec_env import VecEnvWrapper

    return VecEnvWrapper


class VecResidualAction(_vec_env_wrapper()):
    """``ResidualAction`` over an SB3 ``CDRAVecEnv``: one base controller per arm, each reset with
    its arm (``CDRAVecEnv.vec.envs[i]``) and acting on that arm's observation and info
    (``CDRAEnv.last_info``), as ``ResidualAction`` over that arm alone would.

    Args:
        venv: the batched plant (``cdra_gym.envs.sb3.CDRAVecEnv``), under no other wrapper.
        base: the base controller, a name of ``agents.REGISTRY`` (one is made per arm).
        scale, base_kwargs, gate: as in ``ResidualAction``.

    Raises:
        ValueError: as ``ResidualAction``; TypeError for another VecEnv or a base given as an object.
    """

    def __init__(
        self,
        venv: Any,
        base: str = DEFAULT_BASE,
        scale: float = DEFAULT_SCALE,
        base_kwargs: dict | None = None,
        gate: float | None = DEFAULT_GATE,
    ) -> None:
        from cdra_gym.envs.sb3 import CDRAVecEnv

        if not isinstance(venv, CDRAVecEnv):
            raise TypeError(f"VecResidualAction wraps a CDRAVecEnv itself, got {type(venv).__name__}")
        if not isinstance(base, str):
            raise TypeError(f"VecResidualAction makes one base per arm: name it (agents.REGISTRY), got {base!r}")
        space = venv.action_space
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"VecResidualAction needs a Box action space, got {space!r}")
        self.scale = _check_scale(scale)
        self.gate = _check_gate(gate)
        self.base_name = base
        self.arms = list(venv.vec.envs)
        self.bases = [_make_base(base, base_kwargs)[0] for _ in self.arms]
        self._space = space
        super().__init__(venv, action_space=gym.spaces.Box(-1.0, 1.0, shape=space.shape, dtype=np.float32))
        self._obs: np.ndarray | None = None
        self._infos: list[dict[str, Any]] = []

    def _reset_base(self, i: int) -> None:
        self.bases[i].reset(self.arms[i])
        _check_base_mode(self.bases[i], self.base_name, self.arms[i])

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        for i in range(self.num_envs):
            self._reset_base(i)
        self._obs, self._infos = obs, [arm.last_info() for arm in self.arms]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        out = np.empty_like(actions)
        for i, (base, info) in enumerate(zip(self.bases, self._infos, strict=True)):
            weight = correction_weight(info["tracking_error"], self.gate)
            out[i] = residual_action(base.act(self._obs[i], info), actions[i], self.scale, self._space, weight)
        self.venv.step_async(out)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):  # the batch reset these arms within the step
            self._reset_base(int(i))
        self._obs, self._infos = obs, [arm.last_info() for arm in self.arms]
        return obs, rewards, dones, infos


def load_policy(algo: str, path: Path | str, name: str | None = None, scale: float | None = None) -> Agent:
    """The agent of a training run of ``algo`` (a run directory, model zip or rl-zoo run): a
    ``ResidualAgent`` when its recipe has a residual wrapper (base and scale as trained; ``scale``
    replaces the scale), else the plain ``SB3Agent``."""
    from agents.rl.policy import SB3Agent

    policy = SB3Agent(algo, path, name)
    settings = policy.cfg.residual
    if settings is None:
        if scale is not None:
            raise ValueError(f"{path} holds a plain {algo} policy, not a residual one: scale does not apply")
        return policy
    scale = settings.get("scale", DEFAULT_SCALE) if scale is None else scale
    base = settings.get("base", DEFAULT_BASE)
    return ResidualAgent(
        policy,
        base,
        scale,
        name=name or f"residual-{algo}",
        base_kwargs=settings.get("base_kwargs"),
        gate=settings.get("gate", DEFAULT_GATE),
    )


def make_residual_sac(
    path: Path | str | None = None, base: str | None = None, scale: float | None = None, label: str | None = None
) -> ResidualAgent:
    """The residual SAC agent of a training run (``python -m agents.rl.train --algo residual-sac``).

    Args:
        path: the run directory, model zip or rl-zoo run.
        base: the base controller it was trained on, to check (ValueError for another: the
            correction was learnt for that base); None: the recorded one.
        scale: the correction scale to apply (default: the trained one; 0 gives the base alone).
        label: the agent's name in tables (default ``residual-sac``).
    """
    if path is None:
        raise FileNotFoundError(
            "residual-sac has no shipped checkpoint; pass path=<run dir> of "
            "python -m agents.rl.train --algo residual-sac --env CDRA-Track-v0 --out DIR"
        )
    agent = load_policy("sac", path, label or "residual-sac", scale)
    if not isinstance(agent, ResidualAgent):
        raise ValueError(f"{path} holds a plain sac policy, not a residual one (no {RESIDUAL_WRAPPER} in its recipe)")
    if base is not None and base != agent.base_name:
        raise ValueError(f"{path} learnt a correction of {agent.base_name!r}, not of {base!r}")
    return agent
