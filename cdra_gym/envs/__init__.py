"""Gymnasium environments: task logic only (references, observation, reward, render)."""

from cdra_gym.envs.cdra_env import CDRAEnv
from cdra_gym.envs.tracking import CircleEnv, RhombusEnv, TrackEnv

__all__ = ["CDRAEnv", "CircleEnv", "RhombusEnv", "TrackEnv"]
