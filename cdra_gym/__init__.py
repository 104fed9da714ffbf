"""cdra-gym: the open reference simulator and benchmark for cable-driven robotic arms."""

from gymnasium.envs.registration import register

from cdra_gym.physics import ArmParams, ArmSim

__version__ = "0.2.1"

# Table 3: 0.005 s control step; the paper tasks take 20 s = 4000 steps.
register(id="CDRA-Rhombus-v0", entry_point="cdra_gym.envs.cdra_env:RhombusEnv", max_episode_steps=4000)
register(id="CDRA-Circle-v0", entry_point="cdra_gym.envs.cdra_env:CircleEnv", max_episode_steps=4000)
# The reference sets the length of a Track episode: the env truncates when it ends.
register(id="CDRA-Track-v0", entry_point="cdra_gym.envs.cdra_env:TrackEnv")

ENV_IDS = ("CDRA-Rhombus-v0", "CDRA-Circle-v0", "CDRA-Track-v0")

__all__ = ["ENV_IDS", "ArmParams", "ArmSim", "__version__"]
