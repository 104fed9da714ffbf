"""Public wrappers of the CDRA envs, named in the RL track's recipes (``agents/rl/hyperparams/``).

Every wrapper here is an observation wrapper whose ``observation`` works on one observation or on
a batch of them (any leading axes), so that one definition serves a single env, a Gymnasium or an
SB3 vector env, and a trained policy acting on a plain env.

>>> import gymnasium as gym
>>> import cdra_gym
>>> env = TrackingErrorGain(gym.make("CDRA-Rhombus-v0"), gain=20.0)
>>> env.observation_space.shape
(41,)
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from cdra_gym.envs.cdra_env import OBS_GROUPS, observation_layout

__all__ = ["TrackingErrorGain", "WRAPPERS", "wrapper_class"]


class TrackingErrorGain(gym.ObservationWrapper):
    """Multiplies the tracking error and the reference preview of the observation by ``gain``.

    Both are in metres relative to the end effector; the rest of the observation is left as it is.
    A gain of 20 maps 5 cm of error to 1, the scale a policy network with unit-scale inputs learns
    well at (``docs/rl_tuning.md``). The observation space's bounds are scaled alike.

    Args:
        env: a CDRA env (its observation laid out as ``cdra_gym.envs.cdra_env.OBS_GROUPS``).
        gain: the factor, finite and > 0 (1/m).

    Raises:
        ValueError: a gain that is not finite and > 0, or an env whose observation is not a CDRA one.
    """

    def __init__(self, env: gym.Env, gain: float = 20.0) -> None:
        super().__init__(env)
        if isinstance(gain, bool) or not isinstance(gain, (int, float)) or not math.isfinite(gain) or gain <= 0:
            raise ValueError(f"gain must be a finite number > 0, got {gain!r}")
        self.gain = float(gain)
        preview_length = int(getattr(env.unwrapped, "preview_length", -1))
        space = env.observation_space
        if preview_length < 0 or not isinstance(space, gym.spaces.Box):
            raise ValueError(f"TrackingErrorGain wraps a CDRA env, got {env.unwrapped!r}")
        layout = observation_layout(preview_length)
        if space.shape != (layout[OBS_GROUPS[-1]].stop,):
            raise ValueError(f"observation shape {space.shape} is not a CDRA env's of preview_length {preview_length}")
        self.scaled = slice(layout["error"].start, layout["preview"].stop)
        """The observation entries multiplied by ``gain``."""
        self.observation_space = gym.spaces.Box(
            self.observation(space.low), self.observation(space.high), dtype=space.dtype
        )

    def observation(self, observation: Any) -> np.ndarray:
        """``observation`` (one, or a batch along leading axes) with the error and preview scaled."""
        out = np.array(observation, dtype=np.float32, copy=True)
        out[..., self.scaled] *= np.float32(self.gain)
        return out


WRAPPERS: dict[str, type[gym.ObservationWrapper]] = {
    f"{__name__}.{TrackingErrorGain.__name__}": TrackingErrorGain,
}
"""The wrappers a recipe may name, by their import path (as rl-zoo's ``env_wrapper`` spells them)."""


def wrapper_class(path: str) -> type[gym.ObservationWrapper]:
    """The wrapper class named ``path`` (one of WRAPPERS); ValueError naming the valid ones."""
    if path not in WRAPPERS:
        raise ValueError(f"unknown wrapper {path!r}; a recipe may name {', '.join(WRAPPERS)}")
    return WRAPPERS[path]
