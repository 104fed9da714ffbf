"""Gymnasium environments: task logic only (references, observation, reward, render)."""

from cdra_gym.envs.cdra_env import CDRAEnv, CircleEnv, RhombusEnv, TrackEnv

__all__ = ["CDRAEnv", "CircleEnv", "RhombusEnv", "TrackEnv"]
