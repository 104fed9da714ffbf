"""Gymnasium environments for end-effector tracking with the cable-driven arm.

The physics lives in ``cdra_gym.physics``; this module holds only the task: the reference, the
observation, the reward and rendering.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cdra_gym.envs import references as refs
from cdra_gym.envs._docs import DOC_COMMON, DOC_HISTORY
from cdra_gym.envs._kernels import (
    I_EE,
    I_ERR,
    I_JOINT,
    I_JVEL,
    I_LEN,
    I_LINK,
    I_MODE,
    I_ON_STOP,
    I_PULLEY,
    I_REF,
    I_SLACK,
    I_SLIP,
    I_T,
    I_TENSION,
    MODE_CODES,
    N_INFO,
    N_REW,
    N_TF,
    N_TI,
    NOT_FINITE,
    R_REWARD,
    R_SLIP,
    R_SMOOTH,
    R_TRACK,
    T_ACCEL,
    T_PREV,
    T_RADIUS,
    T_SLIP_W,
    T_SMOOTH_W,
    T_SPEED,
    T_TARGET,
    T_TRACK_W,
    env_step,
    info_row,
    observe,
    reward_terms,
)
from cdra_gym.envs.randomize import box_corners, check_randomize, draw
from cdra_gym.envs.rendering import Frame, Renderer
from cdra_gym.physics import (
    ACTION_MODES,
    DEFAULT_ACCEL_LIMIT,
    ArmParams,
    ArmSim,
    ArmState,
    Plant,
    action_for,
    check_action_mode,
    holding_pulley_angles,
    inverse_kinematics,
    pulley_targets,
    reach_residuals,
)
from cdra_gym.physics.kernels import (
    N_CONSTS,
    N_SCRATCH,
    N_STATE,
    P_SPACE,
    S_EE,
    S_OMEGA,
    S_PHI,
    S_PULLEY,
    S_PULLEY_VEL,
    S_SLIPPED,
    S_TIME,
)
from cdra_gym.physics.sim import FUNCTIONS

__all__ = [
    "ACTION_MODES",
    "DEFAULT_ACCEL_LIMIT",
    "OBS_GROUPS",
    "CDRAEnv",
    "action_array",
    "observation_layout",
]

_ACTIVE = np.ones(1, dtype=np.bool_)

OBS_GROUPS = (
    "ee",
    "ref",
    "error",
    "preview",
    "pulley_angles",
    "pulley_speeds",
    "joint_angles",
    "joint_speeds",
    "deflection",
)
"""The observation's entries in order (see the Observation Space table)."""


def observation_layout(preview_length: int) -> dict[str, slice]:
    """Where each of OBS_GROUPS sits in the observation of an env with this preview length."""
    sizes = (2, 2, 2, 2 * preview_length, 3, 3, 3, 3, 3)
    out, start = {}, 0
    for name, size in zip(OBS_GROUPS, sizes, strict=True):
        out[name] = slice(start, start + size)
        start += size
    return out


class CDRAEnv(gym.Env):
    __doc__ = (
        """End-effector tracking with the planar cable-driven arm (base class of all CDRA envs).

    ## Description

    Four rigid links (D fixed along +x from the origin; C, B, A on revolute joints limited to
    +-pi/3) are driven by three base pulleys through cables with elasticity and pi/3 of backlash,
    as in the paper's Fig. 1 and Table 1. The arm hangs in a vertical plane (gravity along -y).
    The end effector, the tip of link A, must follow a reference given one point per 5 ms control
    step. The subclasses fix the reference: CDRA-Rhombus-v0, CDRA-Circle-v0, CDRA-Track-v0.
"""
        + DOC_COMMON
        + DOC_HISTORY
    )

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 200}

    def __init__(
        self,
        reference: np.ndarray | None = None,
        params: ArmParams | Mapping[str, Any] | None = None,
        action_mode: str = "rate",
        accel_limit: float = DEFAULT_ACCEL_LIMIT,
        render_mode: str | None = None,
        preview_length: int = 10,
        preview_stride: int = 10,
        tracking_weight: float = 10.0,
        smooth_weight: float = 0.01,
        slip_weight: float = 0.0,
        init_noise: float = 0.0,
        randomize: Mapping[str, tuple[float, float]] | None = None,
        plant: Callable[[ArmParams, np.ndarray, np.ndarray], Plant] | None = None,
    ) -> None:
        if plant is not None and not callable(plant):
            raise ValueError(
                f"plant must be None or a callable (params, joint_angles, pulley_angles) -> Plant, got {plant!r}"
            )
        if plant is not None and render_mode is not None:
            raise ValueError("render_mode draws the pymunk plant: give none with a plant of your own")
        self.plant = plant
        """What builds each episode's plant (None: the pymunk ArmSim)."""
        self.base_params = ArmParams.from_any(params)
        self.params = self.base_params
        check_action_mode(action_mode)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if int(preview_length) != preview_length or preview_length < 0:
            raise ValueError(f"preview_length must be a non-negative integer, got {preview_length!r}")
        if int(preview_stride) != preview_stride or preview_stride < 1:
            raise ValueError(f"preview_stride must be a positive integer, got {preview_stride!r}")
        for name, value in (
            ("tracking_weight", tracking_weight),
            ("smooth_weight", smooth_weight),
            ("slip_weight", slip_weight),
            ("init_noise", init_noise),
        ):
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not math.isfinite(accel_limit) or accel_limit <= 0:
            raise ValueError(f"accel_limit must be finite and > 0 rad/s^2, got {accel_limit!r}")
        self.accel_limit = float(accel_limit)
        self.base_params.pymunk_steps  # noqa: B018 -- a cable the numerics cannot hold raises here
        self.randomize = check_randomize(randomize, self.base_params)
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.preview_length = int(preview_length)
        self.preview_stride = int(preview_stride)
        self.tracking_weight = float(tracking_weight)
        self.smooth_weight = float(smooth_weight)
        self.slip_weight = float(slip_weight)
        self.init_noise = float(init_noise)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.base_params.control_dt))}
        self._fixed_reference = None if reference is None else refs.validate_reference(reference)

        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        # every plant a reset can draw stays inside the bounds: the largest over the randomised box
        high = np.max([_obs_high(p, self.preview_length) for p in box_corners(self.base_params, self.randomize)], 0)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._obs_high = high
        self._preview_offsets = (np.arange(1, self.preview_length + 1) * self.preview_stride).astype(np.int64)

        self.sim: Plant | None = None
        self._reference = self._fixed_reference if self._fixed_reference is not None else np.zeros((2, 2))
        self._mode_code = MODE_CODES[action_mode]
        size = len(high)
        # the rows the compiled step reads and writes (cdra_gym.envs._kernels): this env's own, or
        # views of a CDRAVectorEnv's batch arrays (``_bind_rows``)
        self._bind_rows(
            (np.zeros((1, 4), dtype=np.int64), np.zeros((1, N_CONSTS)), np.zeros((1, N_STATE))),
            np.zeros((1, N_TF)),
            np.zeros((1, N_TI), dtype=np.int64),
            np.zeros((1, size), dtype=np.float32),
            np.zeros((1, N_REW)),
            np.zeros((1, N_INFO)),
            np.zeros(1, dtype=np.bool_),
            np.zeros((1, size)),
            None,
        )
        # the compiled step's groups of arms sharing a pymunk space: this env's own one
        self._groups = (np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.array([0, 1], dtype=np.int64))
        self._scratch = np.zeros((1, N_SCRATCH))
        self._pool = None
        self._fast = False
        self._started = False
        self._renderer = None
        self._trace: list[np.ndarray] = []

    def _bind_rows(self, plant, tf, ti, obs, rew, info, trunc, high, refs, pool=None) -> None:
        """Keep the env's rows in these (1, n) arrays (see cdra_gym.envs._kernels); ``refs`` is
        the (1, L, 2) array its reference is copied into at reset, or None to use the reference
        itself; ``pool``, the batch's shared pymunk spaces (only the batch then steps the plant)."""
        self._pool = pool
        self._plant_rows = plant
        self._tf, self._ti, self._obs, self._rew, self._info, self._trunc = tf, ti, obs, rew, info, trunc
        self._high = high
        self._high[0] = self._obs_high
        self._refs = refs
        self._ref_rows = refs

    def __getstate__(self) -> dict[str, Any]:
        # the renderer holds pygame and its window: a pickled env (a copy, a subprocess) opens its own
        return {**self.__dict__, "_renderer": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if isinstance(self.sim, ArmSim):
            # the plant came back in rows of its own (it replays its episode): back into the env's
            for dst, src in zip(self._plant_rows, (self.sim._ptrs, self.sim._consts, self.sim._st), strict=True):
                dst[...] = src
            self.sim._bind(*self._plant_rows)
            self._groups[0][0] = self._plant_rows[0][0, P_SPACE]  # the copy's own pymunk space

    # ------------------------------------------------------------------ Gymnasium API
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = action_array(action, "action")
        if a.shape != (3,):
            raise ValueError(f"action must have shape (3,), got {a.shape}")
        t = int(self._ti[0, I_T])
        if t >= len(self.reference) - 1:
            raise RuntimeError(
                f"the episode was truncated at step {t} (the end of the reference); call reset() before step()"
            )
        if self._fast:
            ptrs, consts, states = self._plant_rows
            diverged = env_step(
                FUNCTIONS,
                ptrs,
                consts,
                states,
                self._tf,
                self._ti,
                self._refs,
                self._high,
                self._preview_offsets,
                a[None],
                _ACTIVE,
                self._obs,
                self._rew,
                self._info,
                self._trunc,
                self._groups,
                self._scratch,
            )
            if diverged == NOT_FINITE:
                raise ValueError(f"action must be finite, got {a.tolist()}")
            # the targets, for a pickled plant to replay its episode (ArmSim.__setstate__)
            self.sim._targets.append(self._tf[0, T_TARGET : T_TARGET + 3].copy())
            if diverged >= 0:
                self.sim._check_finite()
        else:
            if not np.isfinite(a).all():
                raise ValueError(f"action must be finite, got {a.tolist()}")
            self._generic_step(a)
        rew = self._rew[0]
        if self.render_mode is not None:
            self._trace.append(self._info[0, I_EE : I_EE + 2].copy())
            if self.render_mode == "human":
                self.render()
        return self._obs[0].copy(), float(rew[R_REWARD]), False, bool(self._trunc[0]), self.last_info()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ValueError(
                f"reset(options=...): {type(self).__name__} takes no options, got {sorted(map(str, options))}; "
                f"the reference, params and randomize are arguments of the env (gym.make)"
            )
        super().reset(seed=seed)
        rng = self.np_random
        self.params = self.base_params
        if self.randomize:
            self.params = self.base_params.replace(**draw(self.randomize, rng))
        self._reference = self._make_reference(rng)
        q = self._start_joint_angles()
        if self.init_noise > 0:
            lim = self.params.joint_limit
            q = np.clip(q + rng.uniform(-self.init_noise, self.init_noise, 3), -lim, lim)
        if self._pool is not None and isinstance(self.sim, ArmSim):
            self._pool.release(self.sim)
        self._start_q = np.array(q, dtype=float)
        self.sim = self._make_plant(q, holding_pulley_angles(q, self.params))
        self._fast = isinstance(self.sim, ArmSim) and self.sim._st is self._plant_rows[2]
        if self._fast and self._pool is None:
            self._groups[0][0] = self._plant_rows[0][0, P_SPACE]
        tf, ti = self._tf[0], self._ti[0]
        tf[:] = 0.0
        tf[T_TRACK_W], tf[T_SMOOTH_W], tf[T_SLIP_W] = self.tracking_weight, self.smooth_weight, self.slip_weight
        tf[T_ACCEL], tf[T_RADIUS] = self.accel_limit, self.params.pulley_radius
        ti[I_T], ti[I_LEN], ti[I_MODE] = 0, len(self.reference), self._mode_code
        if self._ref_rows is None:
            self._refs = self.reference[None]
        else:
            if len(self.reference) > self._ref_rows.shape[1]:
                raise ValueError(
                    f"the reference has {len(self.reference)} points, more than the batch's {self._ref_rows.shape[1]}"
                )
            self._ref_rows[0, : len(self.reference)] = self.reference
        self._rew[0] = 0.0
        self._trunc[0] = False
        if not self._fast:
            self._state_row_from(self.sim.state())
        self._observe()
        self._started = True
        self._trace = [self._info[0, I_EE : I_EE + 2].copy()]
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), self._info_dict(0.0, 0.0, 0.0)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' or 'human' to gym.make"
            )
            return None
        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, self.metadata["render_fps"])
        frame = Frame.from_info(self._get_info({}), self.params, self.reference, self._trace)
        return self._renderer.draw(frame, self.params)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ actions
    def action_for(self, pulley_angles: np.ndarray) -> np.ndarray:
        """The action (float32, in the action space) that brings the pulleys closest to
        ``pulley_angles`` (rad) on the next step, in this env's action mode, from the current
        pulley angles and speed: the inverse of the Action Space table. Call after reset()."""
        if not self._started:
            raise RuntimeError("call reset() before action_for()")
        a = action_for(
            pulley_angles,
            self.action_mode,
            self._pulley_angles(),
            self._pulley_speed,
            self.params,
            self.accel_limit,
        )
        return a.astype(np.float32)

    def pulley_targets_for(self, action: np.ndarray) -> np.ndarray:
        """The pulley targets (rad) ``action`` commands on the next step, before the plant's range
        and rate clipping: the Action Space table (``cdra_gym.physics.pulley_targets``)."""
        if not self._started:
            raise RuntimeError("call reset() before pulley_targets_for()")
        return pulley_targets(
            action, self.action_mode, self._pulley_angles(), self._pulley_speed, self.params, self.accel_limit
        )

    @property
    def reference(self) -> np.ndarray:
        """The episode's reference, (N, 2) in m: a read-only view (the env's step reads the array
        itself, so writing into it would change the reward and the episode)."""
        view = self._reference.view()
        view.flags.writeable = False
        return view

    @property
    def t(self) -> int:
        """Control steps since reset."""
        return int(self._ti[0, I_T])

    @property
    def start_joint_angles(self) -> np.ndarray:
        """The relative joint angles C, B, A (rad) the last reset put the arm at (see Starting
        State): where a controller's inverse kinematics starts. A random CDRA-Track-v0 reference
        starts at the pose it was drawn from, which the inverse kinematics of its first point need
        not find (another branch reaches the same point)."""
        if not self._started:
            raise RuntimeError("call reset() before start_joint_angles")
        return self._start_q.copy()

    @property
    def _pulley_speed(self) -> np.ndarray:
        """The pulley speed over the last step (rad/s), (after - before) / control_dt, which the
        acceleration mode integrates."""
        return self._tf[0, T_SPEED : T_SPEED + 3].copy()

    def _pulley_angles(self) -> np.ndarray:
        return self._plant_rows[2][0, S_PULLEY : S_PULLEY + 3].copy()

    # ------------------------------------------------------------------ task helpers
    @property
    def ref_pos(self) -> np.ndarray:
        """The reference point for the current step, in m."""
        return self.reference[min(self.t, len(self.reference) - 1)].copy()

    def reference_window(self, length: int, start: int | None = None) -> np.ndarray:
        """The next ``length`` reference points from step ``start`` (default: t + 1), repeating the
        last point past the end: what a controller with a preview horizon needs, shape (length, 2)."""
        first = self.t + 1 if start is None else start
        idx = np.minimum(np.arange(first, first + length), len(self.reference) - 1)
        return self.reference[idx].copy()

    def _make_reference(self, rng: np.random.Generator) -> np.ndarray:
        if self._fixed_reference is None:
            raise ValueError("CDRAEnv needs a reference; use CDRA-Track-v0 for random references")
        if self.plant is None:  # a plant of the user's reaches what its model reaches
            _check_reachable(self._fixed_reference, self.params)
        return self._fixed_reference

    def _start_joint_angles(self) -> np.ndarray:
        """The joint angles that put the end effector on the reference's first point."""
        return inverse_kinematics(self.reference[0], self.params)

    def _make_plant(self, joint_angles: np.ndarray, pulley_angles: np.ndarray) -> Plant:
        """The plant of an episode, built on every reset with ``self.params`` at rest at these
        angles (rad): the ``plant`` argument's, or the pymunk ArmSim in this env's rows."""
        if self.plant is not None:
            return self.plant(self.params, joint_angles, pulley_angles)
        return ArmSim.in_rows(
            self._plant_rows, self.params, joint_angles=joint_angles, pulley_angles=pulley_angles, pool=self._pool
        )

    def _generic_step(self, a: np.ndarray) -> None:
        """``step`` for a plant other than ArmSim: the same action map, observation, reward and
        info (the compiled task functions), the plant stepped through its own ``step``."""
        a = np.clip(a, -1.0, 1.0)
        before = self._pulley_angles()
        speed = self._pulley_speed
        target = pulley_targets(a, self.action_mode, before, speed, self.params, self.accel_limit)
        s = self.sim.step(target)
        self._state_row_from(s)
        tf, ti = self._tf[0], self._ti[0]
        tf[T_SPEED : T_SPEED + 3] = (s.pulley_angles - before) / self.params.control_dt
        ti[I_T] += 1
        reward_terms(self._plant_rows[2][0], tf, ti, self._refs[0], a, self._rew[0])
        tf[T_PREV : T_PREV + 3] = a
        self._trunc[0] = ti[I_T] >= ti[I_LEN] - 1
        self._observe()

    def _state_row_from(self, s: ArmState) -> None:
        """Write a plant's ArmState into the state row the compiled task functions read."""
        st = self._plant_rows[2][0]
        st[S_PHI : S_PHI + 3] = s.link_angles
        st[S_OMEGA : S_OMEGA + 3] = np.cumsum(s.joint_velocities)
        st[S_PULLEY : S_PULLEY + 3] = s.pulley_angles
        st[S_PULLEY_VEL : S_PULLEY_VEL + 3] = s.pulley_velocities
        st[S_EE : S_EE + 2] = s.ee_pos
        st[S_SLIPPED : S_SLIPPED + 3] = s.cable_at_slip
        self._generic_state = s

    def _observe(self) -> None:
        st = self._plant_rows[2][0]
        observe(st, self._tf[0], self._ti[0], self._refs[0], self._high[0], self._preview_offsets, self._obs[0])
        if self._fast:
            info_row(st, self._plant_rows[1][0], self._tf[0], self._ti[0], self._refs[0], self._info[0])
        else:
            s, row = self._generic_state, self._info[0]
            info_row(st, self._plant_rows[1][0], self._tf[0], self._ti[0], self._refs[0], row)
            # what the plant itself reports (a surrogate models neither cables nor stops)
            row[I_JOINT : I_JOINT + 3] = s.joint_angles
            row[I_JVEL : I_JVEL + 3] = s.joint_velocities
            row[I_TENSION : I_TENSION + 3] = s.cable_tension
            row[I_ON_STOP : I_ON_STOP + 3] = s.joint_on_stop
            row[I_SLACK : I_SLACK + 3] = s.cable_slack
            row[I_SLIP : I_SLIP + 3] = s.cable_at_slip

    def _info_dict(self, track: float, smooth: float, slip: float) -> dict[str, Any]:
        # one fresh copy of the info row, cut into the entries: no entry shares memory with the
        # env's state or with another entry
        r = self._info[0].copy()
        flags = r[I_ON_STOP : I_SLIP + 3] != 0.0
        return {
            "ee_pos": r[I_EE : I_EE + 2],
            "ref_pos": r[I_REF : I_REF + 2],
            "tracking_error": float(r[I_ERR]),
            "pulley_angles": r[I_PULLEY : I_PULLEY + 3],
            "joint_angles": r[I_JOINT : I_JOINT + 3],
            "link_angles": r[I_LINK : I_LINK + 3],
            "joint_velocities": r[I_JVEL : I_JVEL + 3],
            "cable_tension": r[I_TENSION : I_TENSION + 3],
            "joint_on_stop": flags[0:3],
            "cable_slack": flags[3:6],
            "cable_at_slip": flags[6:9],
            "time": float(self._plant_rows[2][0, S_TIME]),
            "step": int(self._ti[0, I_T]),
            "reward_track": track,
            "reward_smooth": smooth,
            "reward_slip": slip,
        }

    def last_info(self) -> dict[str, Any]:
        """The info dict of the last ``reset()`` or ``step()``, built anew from the env's state: what
        an arm of the batched plant (``CDRAVectorEnv.envs[i]``, stepped with the others) returned
        last, for a controller that acts arm by arm. Call after reset()."""
        if not self._started:
            raise RuntimeError("call reset() before last_info()")
        rew = self._rew[0]
        return self._info_dict(float(rew[R_TRACK]), float(rew[R_SMOOTH]), float(rew[R_SLIP]))

    def _get_info(self, terms: dict[str, float]) -> dict[str, Any]:
        return self._info_dict(
            terms.get("reward_track", 0.0), terms.get("reward_smooth", 0.0), terms.get("reward_slip", 0.0)
        )


def action_array(action: Any, name: str = "action") -> np.ndarray:
    """``action`` as a float64 array; ValueError naming ``name`` for a complex action (its imaginary
    part would be dropped), a masked one with masked entries (the mask would be) and one that is not
    numbers. The shape and finiteness are the caller's to check."""
    if type(action) is np.ndarray and action.dtype.kind == "f":
        return np.asarray(action, dtype=float)  # the common case, checked in nanoseconds
    if np.ma.isMaskedArray(action):
        if np.ma.getmaskarray(action).any():
            raise ValueError(f"{name} has masked entries {action!r}; fill them (np.ma.filled) first")
        action = np.ma.getdata(action)
    if np.iscomplexobj(action):
        raise ValueError(f"{name} must be real, got the complex {np.asarray(action).tolist()}")
    try:
        return np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {action!r}") from None


def _obs_high(p: ArmParams, preview_length: int) -> np.ndarray:
    """The observation's upper bounds for a plant (see the Observation Space table)."""
    pos = max(2.5, p.reach + 0.1)  # the end effector never gets farther from the origin than its reach
    return np.concatenate(
        [
            np.full(4, pos),
            np.full(2 + 2 * preview_length, 2 * pos),
            np.full(3, p.pulley_range),
            np.full(3, p.pulley_max_speed),
            np.full(3, p.joint_limit + 0.1),
            np.full(3, 50.0),
            np.full(3, p.pulley_range + 3 * p.joint_limit + 0.1),  # pulley angle minus link A's
        ]
    ).astype(np.float32)


_REACHABLE: dict[tuple[bytes, float, float], None] = {}


def _check_reachable(reference: np.ndarray, params: ArmParams) -> None:
    """ValueError naming the first point of ``reference`` the arm cannot reach (checked once per
    reference and workspace)."""
    key = (hashlib.sha1(reference.tobytes()).digest(), params.link_length, params.joint_limit)
    if key in _REACHABLE:
        return
    res = reach_residuals(reference, params)
    bad = np.flatnonzero(res > refs.REACH_TOL)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"reference point {i} {reference[i].tolist()} is outside the workspace (the nearest pose found "
            f"is {res[i] * 1e3:.2f} mm away, with joint limits +-{params.joint_limit:.3f} rad); "
            f"{bad.size} of {len(reference)} points are"
        )
    if len(_REACHABLE) > 64:
        _REACHABLE.clear()
    _REACHABLE[key] = None
