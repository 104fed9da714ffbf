"""The tasks' step, compiled: action map, plant step, observation, reward and info of every arm of a
batch in one call (``env_step``), the one implementation behind ``CDRAEnv.step`` (a batch of one)
and ``CDRAVectorEnv.step``.

Per arm, besides the plant's rows (``cdra_gym.physics.kernels``): ``tf`` (the previous action,
the pulley speed the acceleration mode integrates, the reward weights, accel_limit, the pulley
radius, the last pulley targets: the ``T_*`` columns), ``ti`` (step, reference length, action mode), its reference padded to
the batch's longest, and its observation bounds. Outputs: the observation (float32), the reward
and its terms, the info row (``I_*`` columns) and the truncation flag.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cdra_gym.physics import _jitcache, kernels
from cdra_gym.physics.actuation import ACTION_MODES, target_of
from cdra_gym.physics.kernels import begin_step, end_step, new_work, step_grouped
from cdra_gym.physics.sim import JOINT_STOP_TOLERANCE

MODE_CODES = {mode: i for i, mode in enumerate(ACTION_MODES)}
T_PREV, T_SPEED, T_TRACK_W, T_SMOOTH_W, T_ACCEL, T_RADIUS, T_TARGET, T_SLIP_W = 0, 3, 6, 7, 8, 9, 10, 13
N_TF = 14
I_T, I_LEN, I_MODE = 0, 1, 2
N_TI = 3
# info row: end effector, reference, tracking error, pulleys, joint angles, link angles, joint
# speeds, cable tension, and the safety flags (1.0 or 0.0)
I_EE, I_REF, I_ERR, I_PULLEY, I_JOINT, I_LINK, I_JVEL, I_TENSION = 0, 2, 4, 5, 8, 11, 14, 17
I_ON_STOP, I_SLACK, I_SLIP = 20, 23, 26
N_INFO = 29
R_REWARD, R_TRACK, R_SMOOTH, R_SLIP = 0, 1, 2, 3
N_REW = 4
NOT_FINITE = -2
"""What ``env_step`` returns for an action with a NaN or infinite entry (no arm is stepped)."""


@numba.njit(cache=True, inline="always")
def _put(obs, high, i, v):
    """obs[i] = v, NaN (an entry the plant does not model) as 0, clipped to +-high[i], as float32."""
    if math.isnan(v):
        v = 0.0
    hi = high[i]
    obs[i] = np.float32(-hi if v < -hi else (hi if v > hi else v))


@numba.njit(cache=True, inline="always")
def observe(st, tf, ti, ref, high, offsets, obs):
    """The observation of one arm from its state row (the Observation Space table of CDRAEnv):
    NaN (an entry the plant does not model) becomes 0, then every entry is clipped to its bound."""
    n = ti[I_LEN]
    t = min(ti[I_T], n - 1)
    ex, ey = st[kernels.S_EE], st[kernels.S_EE + 1]
    rx, ry = ref[t, 0], ref[t, 1]
    _put(obs, high, 0, ex)
    _put(obs, high, 1, ey)
    _put(obs, high, 2, rx)
    _put(obs, high, 3, ry)
    _put(obs, high, 4, rx - ex)
    _put(obs, high, 5, ry - ey)
    k = 6
    for j in range(offsets.shape[0]):
        m = min(t + offsets[j], n - 1)
        _put(obs, high, k, ref[m, 0] - ex)
        _put(obs, high, k + 1, ref[m, 1] - ey)
        k += 2
    pa, pb, pc = st[kernels.S_PHI], st[kernels.S_PHI + 1], st[kernels.S_PHI + 2]
    wa, wb, wc = st[kernels.S_OMEGA], st[kernels.S_OMEGA + 1], st[kernels.S_OMEGA + 2]
    for i in range(3):
        _put(obs, high, k + i, st[kernels.S_PULLEY + i])
        _put(obs, high, k + 3 + i, st[kernels.S_PULLEY_VEL + i])
        _put(obs, high, k + 12 + i, st[kernels.S_PULLEY + i] - st[kernels.S_PHI + i])
    _put(obs, high, k + 6, pa)
    _put(obs, high, k + 7, pb - pa)
    _put(obs, high, k + 8, pc - pb)
    _put(obs, high, k + 9, wa)
    _put(obs, high, k + 10, wb - wa)
    _put(obs, high, k + 11, wc - wb)


@numba.njit(cache=True, inline="always")
def reward_terms(st, tf, ti, ref, a, out):
    """reward_track = -tracking_weight ||r_t - ee||, reward_smooth = -smooth_weight ||a - a_prev||^2,
    reward_slip = -slip_weight * (cables at their slip force) (the Rewards section of CDRAEnv), at
    the arm's present step; returns the tracking error."""
    t = ti[I_T]
    ex, ey = ref[t, 0] - st[kernels.S_EE], ref[t, 1] - st[kernels.S_EE + 1]
    err = math.hypot(ex, ey)
    d0, d1, d2 = a[0] - tf[T_PREV], a[1] - tf[T_PREV + 1], a[2] - tf[T_PREV + 2]
    track = -tf[T_TRACK_W] * err
    smooth = -tf[T_SMOOTH_W] * (d0 * d0 + d1 * d1 + d2 * d2)
    slipping = 0.0
    for i in range(3):
        if st[kernels.S_SLIPPED + i] != 0.0:
            slipping += 1.0
    slip = -tf[T_SLIP_W] * slipping
    out[R_REWARD], out[R_TRACK], out[R_SMOOTH], out[R_SLIP] = track + smooth + slip, track, smooth, slip
    return err


@numba.njit(cache=True, inline="always")
def info_row(st, cst, tf, ti, ref, info):
    """What ``info`` reports (CDRAEnv's Info section), from the arm's state row."""
    n = ti[I_LEN]
    t = min(ti[I_T], n - 1)
    info[I_EE], info[I_EE + 1] = st[kernels.S_EE], st[kernels.S_EE + 1]
    info[I_REF], info[I_REF + 1] = ref[t, 0], ref[t, 1]
    info[I_ERR] = math.hypot(ref[t, 0] - st[kernels.S_EE], ref[t, 1] - st[kernels.S_EE + 1])
    pa, pb, pc = st[kernels.S_PHI], st[kernels.S_PHI + 1], st[kernels.S_PHI + 2]
    wa, wb, wc = st[kernels.S_OMEGA], st[kernels.S_OMEGA + 1], st[kernels.S_OMEGA + 2]
    info[I_JOINT], info[I_JOINT + 1], info[I_JOINT + 2] = pa, pb - pa, pc - pb
    info[I_JVEL], info[I_JVEL + 1], info[I_JVEL + 2] = wa, wb - wa, wc - wb
    lim = cst[kernels.C_LIM] - JOINT_STOP_TOLERANCE
    for i in range(3):
        info[I_PULLEY + i] = st[kernels.S_PULLEY + i]
        info[I_LINK + i] = st[kernels.S_PHI + i]
        info[I_TENSION + i] = st[kernels.S_CABLE + i] / tf[T_RADIUS]
        q = info[I_JOINT + i]
        info[I_ON_STOP + i] = 1.0 if st[kernels.S_PUSHED + i] != 0.0 or abs(q) >= lim else 0.0
        info[I_SLACK + i] = 1.0 if st[kernels.S_PULLED + i] == 0.0 else 0.0
        info[I_SLIP + i] = 1.0 if st[kernels.S_SLIPPED + i] != 0.0 else 0.0


SC_ACTION = kernels.N_SCRATCH - 6
SC_BEFORE = kernels.N_SCRATCH - 3


@numba.njit(cache=True)
def env_step(
    fn, ptrs, consts, states, tf, ti, refs, high, offsets, actions, active, obs, rew, info, trunc, groups, scratch
):
    """One step of every active arm's task: the action (clipped to [-1, 1]) becomes pulley targets
    in the arm's action mode (``cdra_gym.physics.actuation.target_of``), the plant takes a control
    step, and the observation, reward, info row and truncation flag follow. The active arms step
    in ``groups = (spaces, order, starts)``, arms that share a pymunk space
    (``cdra_gym.physics.kernels.step_grouped``); ``scratch`` has a row per arm. Returns the index
    of the first arm whose state stopped being finite, -1 if none did, or NOT_FINITE, before
    stepping any arm, if an active arm's action is not finite."""
    n_arms = ptrs.shape[0]
    for k in range(n_arms):
        if active[k]:
            for j in range(3):
                if not math.isfinite(actions[k, j]):
                    return NOT_FINITE
    work = new_work()
    target = np.empty(3)
    for k in range(n_arms):
        if not active[k]:
            continue
        st, cst, f, sc = states[k], consts[k], tf[k], scratch[k]
        mode = ti[k, I_MODE]
        for j in range(3):
            x = np.float64(actions[k, j])
            a = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
            sc[SC_ACTION + j] = a
            sc[SC_BEFORE + j] = st[kernels.S_PULLEY + j]
            target[j] = target_of(
                a,
                mode,
                st[kernels.S_PULLEY + j],
                f[T_SPEED + j],
                cst[kernels.C_RATE],
                cst[kernels.C_RANGE],
                cst[kernels.C_DT],
                f[T_ACCEL],
            )
            f[T_TARGET + j] = target[j]
        begin_step(st, cst, target, sc)
    spaces, order, starts = groups
    step_grouped(fn, spaces, order, starts, ptrs, consts, states, scratch, work)
    diverged = -1
    for k in range(n_arms):
        if not active[k]:
            continue
        st, cst, f, i, sc = states[k], consts[k], tf[k], ti[k], scratch[k]
        if end_step(fn, ptrs[k], cst, st, sc) and diverged < 0:
            diverged = k
        for j in range(3):
            f[T_SPEED + j] = (st[kernels.S_PULLEY + j] - sc[SC_BEFORE + j]) / cst[kernels.C_DT]
        i[I_T] += 1
        reward_terms(st, f, i, refs[k], sc[SC_ACTION : SC_ACTION + 3], rew[k])
        for j in range(3):
            f[T_PREV + j] = sc[SC_ACTION + j]
        trunc[k] = i[I_T] >= i[I_LEN] - 1
        observe(st, f, i, refs[k], high[k], offsets, obs[k])
        info_row(st, cst, f, i, refs[k], info[k])
    return diverged


_jitcache.refresh(__name__)  # a cache compiled from other kernel sources is flushed (see _jitcache)
