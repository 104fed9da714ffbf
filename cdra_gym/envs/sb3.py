"""stable-baselines3's ``VecEnv`` over a ``CDRAVectorEnv``: SB3 trains on the batched plant.

SB3 resets an env within the step that ends its episode and passes the last observation in
``infos[i]["terminal_observation"]``, with ``infos[i]["TimeLimit.truncated"]`` (every CDRA episode
ends by truncation at the end of its reference). The per-arm info dicts carry those, and the keys
named in ``info_keys`` (none by default: building N dicts of arrays per step costs more than the
step of a small batch).

>>> from stable_baselines3 import PPO  # doctest: +SKIP
>>> env = CDRAVecEnv("CDRA-Track-v0", num_envs=16, seed=0)  # doctest: +SKIP
>>> PPO("MlpPolicy", env, n_steps=64).learn(2048)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - SB3 is an optional dependency
    raise ImportError(
        "cdra_gym.envs.sb3 needs stable-baselines3: pip install 'cdra-gym[agents]' or stable-baselines3"
    ) from exc

from cdra_gym.envs.cdra_env import action_array
from cdra_gym.envs.vector import CDRAVectorEnv

__all__ = ["CDRAVecEnv"]


class CDRAVecEnv(VecEnv):
    """N arms of a CDRA id as an SB3 ``VecEnv`` (one compiled call per step).

    Args:
        env_id: a registered CDRA id.
        num_envs: the number of arms.
        seed: arm i's first reset uses seed + i (None: unseeded).
        info_keys: info entries copied into each arm's info dict every step.
        **kwargs: the env's arguments (as for ``gym.make``).
    """

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        seed: int | None = None,
        info_keys: Iterable[str] = (),
        **kwargs: Any,
    ) -> None:
        vec = gym.make_vec(
            env_id,
            num_envs=num_envs,
            vectorization_mode="vector_entry_point",
            autoreset_mode=AutoresetMode.DISABLED,
            **kwargs,
        )
        self.vec: CDRAVectorEnv = vec.unwrapped
        self.render_mode = self.vec.render_mode
        super().__init__(num_envs, self.vec.single_observation_space, self.vec.single_action_space)
        self.info_keys = tuple(info_keys)
        self._seed = seed
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        seed = self._seed
        self._seed = None  # later resets continue each arm's own generator
        obs, _ = self.vec.reset(seed=seed)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(action_array(actions, "actions"), dtype=np.float32).reshape(self.num_envs, -1)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.vec.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{k: info[k][i] for k in self.info_keys} for i in range(self.num_envs)]
        if dones.any():
            ended = np.flatnonzero(dones)
            for i in ended:
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            fresh, _ = self.vec.reset(options={"reset_mask": dones})
            obs = np.where(dones[:, None], fresh, obs)
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.vec.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        if attr_name == "render_mode":  # the batch renders its first arm
            return [self.vec.render_mode for _ in self._get_indices(indices)]
        return [getattr(self.vec.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.vec.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        return [
            getattr(self.vec.envs[i], method_name)(*method_args, **method_kwargs) for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.vec.render()] + [None] * (self.num_envs - 1)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]
