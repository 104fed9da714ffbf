"""cdra-gym: the open reference simulator and benchmark for cable-driven robotic arms.

Importing it registers the environments: the paper's tasks CDRA-Rhombus-v0, CDRA-Circle-v0 and
CDRA-Track-v0, and each of them in the harder worlds of ``cdra_gym.envs.presets``
(CDRA-<Task>-<World>-v0). ``ENV_IDS`` lists them all. Every id has a native vector env:
``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` steps N arms in one
compiled call (``cdra_gym.envs.vector``).
"""

from gymnasium.envs.registration import register

from cdra_gym.envs.presets import TASKS, WORLDS, entry_name, env_id
from cdra_gym.physics import ArmParams, ArmSim
from cdra_gym.tasks import TITLES

__version__ = "0.4.0"

# No max_episode_steps: the reference is the one source of an episode's length (the env truncates
# at its end), so a 20 s task lasts 20 s at any control_dt; a fixed TimeLimit would cut it short.
for _task in TASKS:
    register(
        id=env_id(_task),
        entry_point=f"cdra_gym.envs.tracking:{TASKS[_task].__name__}",
        vector_entry_point=f"cdra_gym.envs.vector:{TITLES[_task].name}",
    )
for _world in WORLDS:
    for _task in TASKS:
        register(
            id=env_id(_task, _world),
            entry_point=f"cdra_gym.envs.presets:{entry_name(_task, _world)}",
            vector_entry_point=f"cdra_gym.envs.vector:{entry_name(_task, _world)}",
        )

ENV_IDS = tuple(env_id(t) for t in TASKS) + tuple(env_id(t, w) for w in WORLDS for t in TASKS)
"""Every registered id: the paper's tasks first, then each world's."""

__all__ = ["ENV_IDS", "ArmParams", "ArmSim", "__version__"]
