"""Recorded trajectories of the plant and the envs, to check a reimplementation bit for bit.

The plant is chaotic (an error of 1e-14 rad at the joints grows to 2e-3 rad in ten steps), so a
second implementation is compared with the first by equality of every bit, never "close". Each case
drives an ``ArmSim`` with pulley targets, or a registered env with actions, that reach the joint
stops, cable slip, slack cables and pulley stops; every control step's whole record (the state, or
the observation, flags and info) is reduced to a SHA-256 digest, stored with the end effector's
path for diagnosis in ``tests/data/trajectories/<case>.npz``. The reward's terms and the tracking
error, which never feed back into the plant, are stored as numbers and compared to 1e-12: they
are norms whose last bit depends on the hypot and dot-product routines (CPython's math.hypot,
numpy's dot and the C library's hypot round differently).

    python -m tests.trajectories   # re-records every case (only when the physics is meant to change)
"""

from __future__ import annotations

import hashlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np

import cdra_gym  # noqa: F401 -- registers the ids
from cdra_gym.physics import ArmParams, ArmSim, ArmState, pulley_targets

DATA = Path(__file__).parent / "data" / "trajectories"
STEPS = 800

SIM_CASES: dict[str, dict] = {
    "sim-default": {},
    "sim-horizontal": {"gravity": 0.0},
    "sim-soft": {"cable_stiffness": 50.0, "cable_damping": 0.05},
    "sim-payload": {"payload_mass": 0.4, "backlash": 1.2},
    "sim-stiff": {"cable_stiffness": 1e6, "cable_damping": 2e3},
    "sim-slip": {"cable_max_tension": 40.0, "payload_mass": 0.2},
}
"""ArmParams overrides of the plant-level cases (each starts from an inclined pose)."""

ENV_CASES: dict[str, dict] = {
    **{f"env-{env_id}": {"id": env_id} for env_id in cdra_gym.ENV_IDS},
    "env-CDRA-Track-v0-position": {"id": "CDRA-Track-v0", "action_mode": "position"},
    "env-CDRA-Circle-Horizontal-v0-acceleration": {"id": "CDRA-Circle-Horizontal-v0", "action_mode": "acceleration"},
}
"""The env-level cases: every registered id in rate mode, and the other action modes."""


def actions(seed: int, steps: int = STEPS) -> np.ndarray:
    """Actions in [-1, 1]^3 that visit every regime: uniform noise, bang-bang runs long enough to
    drive the pulleys and joints onto their stops, and holds (zero actions, where the links ring)."""
    rng = np.random.default_rng(seed)
    out = np.empty((steps, 3))
    t = 0
    while t < steps:
        kind, length = rng.integers(3), int(rng.integers(20, 160))
        block = slice(t, min(t + length, steps))
        n = block.stop - block.start
        if kind == 0:
            out[block] = rng.uniform(-1.0, 1.0, (n, 3))
        elif kind == 1:
            out[block] = rng.choice([-1.0, 1.0], 3)
        else:
            out[block] = 0.0
        t += length
    return out


def _digest(*parts: object) -> bytes:
    h = hashlib.sha256()
    for part in parts:
        h.update(np.ascontiguousarray(part).tobytes() if isinstance(part, np.ndarray) else repr(part).encode())
    return h.digest()


def _state_digest(s: ArmState) -> bytes:
    return _digest(
        s.time,
        s.ee_pos,
        s.joint_angles,
        s.joint_velocities,
        s.link_angles,
        s.pulley_angles,
        s.pulley_velocities,
        s.cable_tension,
        s.joint_on_stop,
        s.cable_slack,
        s.cable_at_slip,
    )


NORMS = ("reward_track", "reward_smooth", "tracking_error")
"""The info entries compared as numbers, not bits (with the reward)."""
UNRECORDED = ("reward_slip",)
"""Info entries younger than the recordings (0 at the default weights the cases run with, and
checked in tests/test_envs.py), left out of the digest."""


def _info_digest(info: dict) -> list:
    return [(k, info[k]) for k in sorted(info) if k not in NORMS and k not in UNRECORDED]


def _norms(reward: float, info: dict) -> np.ndarray:
    return np.array([reward, *(info[k] for k in NORMS)])


def run_sim_case(name: str) -> Iterator[tuple[bytes, np.ndarray, np.ndarray]]:
    """(digest, ee_pos, no norms) of every control step of a plant-level case, its start first."""
    p = ArmParams().replace(**SIM_CASES[name])
    sim = ArmSim(p, joint_angles=np.array([0.4, -0.5, 0.6]))
    s = sim.state()
    yield _state_digest(s), s.ee_pos, np.zeros(4)
    speed = np.zeros(3)
    for a in actions(sum(map(ord, name))):
        before = s.pulley_angles
        s = sim.step(pulley_targets(a, "rate", before, speed, p))
        speed = (s.pulley_angles - before) / p.control_dt
        yield _state_digest(s), s.ee_pos, np.zeros(4)


def run_env_case(name: str, make=gym.make) -> Iterator[tuple[bytes, np.ndarray, np.ndarray]]:
    """(digest, ee_pos, norms) of the reset and every step of an env-level case (resetting at
    the end of an episode with the next seed)."""
    case = dict(ENV_CASES[name])
    kwargs = {"duration": 1.5} if case["id"].startswith("CDRA-Track") else {}
    env = make(case.pop("id"), **kwargs, **case)
    seed = 7
    obs, info = env.reset(seed=seed)
    yield _digest(obs, *_info_digest(info)), info["ee_pos"], _norms(0.0, info)
    for a in actions(sum(map(ord, name))).astype(np.float32):
        obs, reward, terminated, truncated, info = env.step(a)
        yield _digest(obs, terminated, truncated, *_info_digest(info)), info["ee_pos"], _norms(reward, info)
        if terminated or truncated:
            seed += 1
            obs, info = env.reset(seed=seed)
            yield _digest(obs, *_info_digest(info)), info["ee_pos"], _norms(0.0, info)


def run_case(name: str) -> Iterator[tuple[bytes, np.ndarray, np.ndarray]]:
    return run_sim_case(name) if name in SIM_CASES else run_env_case(name)


def record() -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    revision = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    for name in [*SIM_CASES, *ENV_CASES]:
        digests, ee, norms = zip(*run_case(name), strict=True)
        np.savez_compressed(
            DATA / f"{name}.npz",
            digests=np.frombuffer(b"".join(digests), dtype=np.uint8).reshape(-1, 32),
            ee_pos=np.array(ee),
            norms=np.array(norms),
            revision=np.array(revision),
        )
        print(f"{name}: {len(digests)} records")


if __name__ == "__main__":
    record()
