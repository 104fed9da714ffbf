"""A native Gymnasium VectorEnv for every CDRA id: N arms stepped in one compiled call per step.

``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` (the default mode for these
ids) builds N envs of the id, each with its own parameters (the Randomized world draws per arm, with
its own number of pymunk steps), its own RNG and its own reference, and steps them together
(``cdra_gym.envs._kernels.env_step``). Arm i of a batch seeded with s_i gives the observation,
reward, flags and info of a single env seeded s_i, bit for bit, through its autoresets.

>>> import gymnasium as gym, numpy as np, cdra_gym
>>> envs = gym.make_vec("CDRA-Rhombus-v0", num_envs=4, vectorization_mode="vector_entry_point")
>>> obs, info = envs.reset(seed=0)
>>> obs.shape, info["ee_pos"].shape
((4, 41), (4, 2))
>>> obs, reward, terminated, truncated, info = envs.step(np.zeros((4, 3), dtype=np.float32))
>>> reward.shape, truncated.tolist()
((4,), [False, False, False, False])

Autoreset: every mode of Gymnasium 1.x (``autoreset_mode``): ``NEXT_STEP`` (the default: the step
after an episode ends resets that arm, ignores its action and returns its first observation with
reward 0), ``SAME_STEP`` (the arm resets within the step that ended it; the last observation and
info are in ``info["final_obs"]`` and ``info["final_info"]``) and ``DISABLED`` (``reset(options=
{"reset_mask": mask})`` resets the chosen arms). ``render()`` draws the first arm.

The observations, rewards, flags and every info array (each ``"_key"`` mask and ``final_info``'s
too) are fresh arrays: writing into them changes nothing in the batch nor in another output.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from cdra_gym.envs import _kernels as K
from cdra_gym.envs import references as refs
from cdra_gym.envs.cdra_env import CDRAEnv, action_array
from cdra_gym.physics._chipmunk import address
from cdra_gym.physics.kernels import N_CONSTS, N_SCRATCH, N_STATE, S_TIME
from cdra_gym.physics.sim import FUNCTIONS, SpacePool

__all__ = ["CDRAVectorEnv", "make_vector"]

_ARRAY_KEYS = {
    "ee_pos": (K.I_EE, 2),
    "ref_pos": (K.I_REF, 2),
    "pulley_angles": (K.I_PULLEY, 3),
    "joint_angles": (K.I_JOINT, 3),
    "link_angles": (K.I_LINK, 3),
    "joint_velocities": (K.I_JVEL, 3),
    "cable_tension": (K.I_TENSION, 3),
}
_FLAG_KEYS = {"joint_on_stop": K.I_ON_STOP, "cable_slack": K.I_SLACK, "cable_at_slip": K.I_SLIP}


def _max_reference_length(env: CDRAEnv) -> int:
    if env._fixed_reference is not None:
        return len(env._fixed_reference)
    return refs.n_points(env.duration, env.base_params.control_dt)


class CDRAVectorEnv(VectorEnv):
    """N CDRA envs stepped as one batch (see the module docstring).

    Args:
        envs: the envs, all of one id and arguments (built by ``make_vector``).
        autoreset_mode: a ``gymnasium.vector.AutoresetMode`` (or its value), NEXT_STEP by default.
    """

    def __init__(self, envs: Sequence[CDRAEnv], autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP) -> None:
        if not envs:
            raise ValueError("CDRAVectorEnv needs at least one env")
        self.envs = list(envs)
        first = self.envs[0]
        for e in self.envs[1:]:
            if e.observation_space != first.observation_space or e.action_mode != first.action_mode:
                raise ValueError("every env of a CDRAVectorEnv must have the same spaces and action mode")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.num_envs = n = len(self.envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.metadata = {**first.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = first.render_mode
        self.spec = None

        size = first.observation_space.shape[0]
        length = max(_max_reference_length(e) for e in self.envs)
        self._ptrs = np.zeros((n, 4), dtype=np.int64)
        self._consts = np.zeros((n, N_CONSTS))
        self._states = np.zeros((n, N_STATE))
        self._tf = np.zeros((n, K.N_TF))
        self._ti = np.zeros((n, K.N_TI), dtype=np.int64)
        self._obs = np.zeros((n, size), dtype=np.float32)
        self._rew = np.zeros((n, K.N_REW))
        self._info = np.zeros((n, K.N_INFO))
        self._trunc = np.zeros(n, dtype=np.bool_)
        self._high = np.zeros((n, size))
        self._refs = np.zeros((n, length, 2))
        self._scratch = np.zeros((n, N_SCRATCH))
        # arms with the same pymunk step share a pymunk space: one cpSpaceStep moves them all
        self._pool = SpacePool()
        self._groups_version = -1
        self._groups: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._grouped = np.zeros(n, dtype=np.bool_)
        """Which arms the groups step (rebuilt with them)."""
        for i, e in enumerate(self.envs):
            rows = slice(i, i + 1)
            e._bind_rows(
                (self._ptrs[rows], self._consts[rows], self._states[rows]),
                self._tf[rows],
                self._ti[rows],
                self._obs[rows],
                self._rew[rows],
                self._info[rows],
                self._trunc[rows],
                self._high[rows],
                self._refs[rows],
                pool=self._pool,
            )
        self._preview_offsets = first._preview_offsets
        self._needs_reset = np.zeros(n, dtype=np.bool_)
        self._started = False

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset needs {n} seeds, got {len(seeds)}")
        options = dict(options or {})
        unknown = sorted(map(str, set(options) - {"reset_mask"}))
        if unknown:
            raise ValueError(
                f"reset(options=...): CDRAVectorEnv takes only options={{'reset_mask': mask}} "
                f"(autoreset_mode DISABLED), got {unknown}"
            )
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        else:
            mask = np.asarray(mask, dtype=np.bool_)
            if mask.shape != (n,):
                raise ValueError(f"reset_mask must have shape ({n},), got {mask.shape}")
            if self.autoreset_mode is not AutoresetMode.DISABLED and not mask.all():
                raise ValueError("reset_mask is for autoreset_mode DISABLED")
        for i in np.flatnonzero(mask):
            self.envs[i].reset(seed=seeds[i])
        self._needs_reset[mask] = False
        self._rew[mask] = 0.0
        self._started = True
        return self._obs.copy(), self._infos(self._info.copy(), np.zeros((n, K.N_REW)))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = action_array(actions, "actions")
        if a.shape != (self.num_envs, 3):
            raise ValueError(f"actions must have shape ({self.num_envs}, 3), got {a.shape}")
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            if self._needs_reset.any():
                for i in np.flatnonzero(self._needs_reset):
                    self.envs[i].reset()
            active = ~self._needs_reset
        else:
            over = self._ti[:, K.I_T] >= self._ti[:, K.I_LEN] - 1
            if over.any():
                i = int(np.flatnonzero(over)[0])
                raise RuntimeError(f"arm {i}'s episode was truncated; reset it (reset_mask) before step()")
            active = np.ones(self.num_envs, dtype=np.bool_)
        self._pool.sync({id(self.envs[i].sim) for i in np.flatnonzero(active)} if self._pool.changing else set())
        diverged = K.env_step(
            FUNCTIONS,
            self._ptrs,
            self._consts,
            self._states,
            self._tf,
            self._ti,
            self._refs,
            self._high,
            self._preview_offsets,
            a,
            active,
            self._obs,
            self._rew,
            self._info,
            self._trunc,
            self._arm_groups(active),
            self._scratch,
        )
        if diverged == K.NOT_FINITE:
            bad = int(np.flatnonzero(~np.isfinite(a).all(axis=1) & active)[0])
            raise ValueError(f"actions must be finite, got {a[bad].tolist()} for arm {bad}")
        if diverged >= 0:
            self.envs[diverged].sim._check_finite()
        reward = np.where(active, self._rew[:, K.R_REWARD], 0.0)
        terms = np.where(active[:, None], self._rew, 0.0)
        truncated = self._trunc & active
        terminated = np.zeros(self.num_envs, dtype=np.bool_)
        if self.render_mode is not None and active[0]:
            self.envs[0]._trace.append(self._info[0, K.I_EE : K.I_EE + 2].copy())
            if self.render_mode == "human":
                self.envs[0].render()
        info = self._infos(self._info.copy(), terms)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._needs_reset = truncated.copy()
        elif self.autoreset_mode is AutoresetMode.SAME_STEP and truncated.any():
            final_obs = self._obs.copy()
            for i in np.flatnonzero(truncated):
                self.envs[i].reset()
            info["final_obs"] = np.where(truncated[:, None], final_obs, np.nan).astype(np.float32)
            # copies: the last info keeps its own arrays when the fresh arms' entries replace them
            info["final_info"] = {k: v.copy() for k, v in info.items() if k != "final_obs"}
            info["_final_obs"], info["_final_info"] = truncated.copy(), truncated.copy()
            fresh = self._infos(self._info.copy(), np.zeros((self.num_envs, K.N_REW)))
            for k in fresh:
                if not k.startswith("_"):
                    info[k] = np.where(
                        truncated.reshape((-1,) + (1,) * (fresh[k].ndim - 1)), fresh[k], info["final_info"][k]
                    )
        return self._obs.copy(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        return self.envs[0].render()

    def close_extras(self, **kwargs: Any) -> None:
        for e in self.envs:
            e.close()

    # ------------------------------------------------------------------ helpers
    def _arm_groups(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compiled step's groups: per shared pymunk space its address and its arms' indices."""
        if self._groups_version != self._pool.version:
            index = {id(e.sim): i for i, e in enumerate(self.envs)}
            spaces, order, starts = [], [], [0]
            for key, members in self._pool.members.items():
                if members:
                    spaces.append(address(self._pool.spaces[key]))
                    order.extend(index[id(sim)] for sim in members)
                    starts.append(len(order))
            self._groups = (
                np.array(spaces, dtype=np.int64),
                np.array(order, dtype=np.int64),
                np.array(starts, dtype=np.int64),
            )
            self._groups_version = self._pool.version
            self._grouped = np.zeros(self.num_envs, dtype=np.bool_)
            self._grouped[self._groups[1]] = True
        if not np.array_equal(self._grouped, active):
            raise RuntimeError("an arm in a shared pymunk space is not stepped, or a stepped arm is in none")
        return self._groups

    def _infos(self, rows: np.ndarray, terms: np.ndarray) -> dict[str, Any]:
        """The batch's info, in Gymnasium's vector layout (a "_key" mask beside every key)."""
        n = self.num_envs
        out: dict[str, Any] = {}
        for key, (start, width) in _ARRAY_KEYS.items():
            out[key] = rows[:, start : start + width]
        out["tracking_error"] = rows[:, K.I_ERR]
        flags = rows[:, K.I_ON_STOP : K.I_SLIP + 3] != 0.0
        for key, start in _FLAG_KEYS.items():
            out[key] = flags[:, start - K.I_ON_STOP : start - K.I_ON_STOP + 3]
        out["time"] = self._states[:, S_TIME].copy()
        out["step"] = self._ti[:, K.I_T].copy()
        out["reward_track"] = terms[:, K.R_TRACK].copy()
        out["reward_smooth"] = terms[:, K.R_SMOOTH].copy()
        out["reward_slip"] = terms[:, K.R_SLIP].copy()
        masks = np.ones((len(out), n), dtype=np.bool_)  # a row of its own per key: no two entries overlap
        for key, mask in zip(list(out), masks, strict=True):
            out["_" + key] = mask
        return out


def make_vector(
    env_fn: Callable[..., CDRAEnv],
    num_envs: int,
    autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    render_mode: str | None = None,
    **kwargs: Any,
) -> CDRAVectorEnv:
    """``num_envs`` envs built by ``env_fn(**kwargs)`` (the first with ``render_mode``), as one batch."""
    if int(num_envs) != num_envs or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    kwargs.pop("max_episode_steps", None)
    envs = [env_fn(render_mode=render_mode if i == 0 else None, **kwargs) for i in range(int(num_envs))]
    return CDRAVectorEnv(envs, autoreset_mode=autoreset_mode)


def _task_entry(task: str) -> Callable[..., CDRAVectorEnv]:
    def entry(num_envs: int = 1, **kwargs: Any) -> CDRAVectorEnv:
        from cdra_gym.envs.presets import TASKS

        return make_vector(TASKS[task], num_envs, **kwargs)

    entry.__name__ = entry.__qualname__ = task.lower()
    entry.__doc__ = f"The vector entry point of CDRA-{task}-v0."
    return entry


def _register_task_entries() -> None:
    # one vector entry point per task, a module attribute named as the task (rhombus, circle, track)
    from cdra_gym.tasks import TASKS

    for t in TASKS.values():
        globals()[t.name] = _task_entry(t.title)


_register_task_entries()


def _preset_entry(task: str, world: str) -> Callable[..., CDRAVectorEnv]:
    from cdra_gym.envs import presets

    def entry(num_envs: int = 1, **kwargs: Any) -> CDRAVectorEnv:
        presets.refuse_task_and_world(task, world, kwargs)
        return make_vector(presets.make, num_envs, task=task, world=world, **kwargs)

    entry.__name__ = entry.__qualname__ = presets.entry_name(task, world)
    entry.__doc__ = f"The vector entry point of {presets.env_id(task, world)}."
    return entry


def _register_preset_entries() -> None:
    # one entry point per id, a module attribute (gymnasium's "module:attribute" entry points)
    from cdra_gym.envs.presets import TASKS, WORLDS

    for world in WORLDS:
        for task in TASKS:
            entry = _preset_entry(task, world)
            globals()[entry.__name__] = entry


_register_preset_entries()
