"""cdra-gym: the open reference simulator and benchmark for cable-driven robotic arms.

Importing it registers the environments: the paper's tasks CDRA-Rhombus-v0, CDRA-Circle-v0 and
CDRA-Track-v0, and each of them in the harder worlds of ``cdra_gym.envs.presets``
(CDRA-<Task>-<World>-v0). ``ENV_IDS`` lists them all.
"""

from gymnasium.envs.registration import register

from cdra_gym.envs.presets import TASKS, WORLDS, env_id
from cdra_gym.physics import ArmParams, ArmSim

__version__ = "0.2.1"

# Table 3: 0.005 s control step; the paper tasks take 20 s = 4000 steps. The reference sets the
# length of a Track episode: the env truncates when it ends.
_MAX_EPISODE_STEPS = {"Rhombus": 4000, "Circle": 4000, "Track": None}

for _task in TASKS:
    register(
        id=env_id(_task),
        entry_point=f"cdra_gym.envs.cdra_env:{TASKS[_task].__name__}",
        max_episode_steps=_MAX_EPISODE_STEPS[_task],
    )
for _world in WORLDS:
    for _task in TASKS:
        register(
            id=env_id(_task, _world),
            entry_point="cdra_gym.envs.presets:make",
            kwargs={"task": _task, "world": _world},
            max_episode_steps=_MAX_EPISODE_STEPS[_task],
        )

ENV_IDS = tuple(env_id(t) for t in TASKS) + tuple(env_id(t, w) for w in WORLDS for t in TASKS)
"""Every registered id: the paper's tasks first, then each world's."""

__all__ = ["ENV_IDS", "ArmParams", "ArmSim", "__version__"]
