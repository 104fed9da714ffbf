"""Chirp excitation of the plant and the recorded datasets (the paper's section 2.2).

Each *record* starts at rest in the home pose, pulleys at the angles that hold it, then drives the
three pulleys with independent linear chirps (instantaneous frequency rising or falling linearly in
time), each with its own random band, direction, phase, amplitude and centre. Records are recorded
at the control step: sample k holds the pulley angles after step k (the commanded angles after the
plant's rate limit) and the end-effector position at the same instant, with the rest of the state.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from agents.classical import InverseDeadband
from cdra_gym.physics import ArmBatch, ArmParams, absolute_angles, forward_kinematics, holding_pulley_angles
from cdra_gym.provenance import git_revision

STATE_FIELDS = ("ee_pos", "pulley_angles", "joint_angles", "joint_velocities", "link_angles", "cable_tension")
"""ArmState fields recorded per sample (arrays keyed by these names in a Dataset)."""


MODES = ("joint", "pulley")
"""The values of ``ChirpConfig.mode``."""

HOLDS = ("auto", "load", "acceleration", "feedback")
"""The values of ``ChirpConfig.hold``."""

NOT_A_FLAG = {"flag": None}
"""Field metadata: the field is no flag of ``python -m agents.sysid`` (``agents.sysid.flags``), its
default is what every run uses."""


@dataclass(frozen=True)
class ChirpConfig:
    """Excitation settings; every field is stored with the dataset.

    The defaults sweep each joint over its range (chirp amplitudes 0.6-1.0 joint_limit, softly held
    0.06 rad inside the stops) with no link past +-1.15 rad, and send the pulleys the angles that
    hold that pose with the backlash taken up against gravity (link angle + pi/6; ``hold``). The pulleys then
    span about [-0.6, 1.7] rad: the angles that hold the rhombus and the circle ([-0.55, 1.6]) and
    the part of the MPC's range |u| <= pi/3 that holds the arm in the tasks' workspace. The band
    (0.02-0.1 Hz rising or falling to 0.2-0.4 Hz) keeps the cables loaded; docs/sysid.md gives the
    measurements behind these choices.

    Each field is a flag of ``python -m agents.sysid`` (``agents.sysid.flags``: its docstring is the
    help, a ``_min``/``_max`` pair is one flag taking MIN MAX) unless its metadata says otherwise.
    """

    mode: str = field(default="joint", metadata={"choices": MODES})
    """"joint": a chirp per joint, mapped to the pulleys through the cable coupling and the holding
    offset (each pulley's signal is the sum of the chirps of the joints inboard of its link);
    "pulley": an independent chirp per pulley, the paper's literal setting (docs/sysid.md measures
    why it is not the default: it drives the joints into their stops and slackens the cables)."""
    n_records: int = field(default=10, metadata={"flag": "records"})
    """Number of independent records, each from rest in the home pose."""
    record_duration: float = field(default=8.0, metadata={"flag": "duration"})
    """Length of each record, in s."""
    amplitude_min: float = 0.6
    """Smallest chirp amplitude, as a fraction of joint_limit ("joint") or of pi/2 ("pulley"),
    drawn uniformly per chirp and record."""
    amplitude_max: float = 1.0
    """Largest chirp amplitude, same unit as amplitude_min."""
    centre_spread: float = field(default=0.15, metadata=NOT_A_FLAG)
    """Each chirp is centred on the home pose (joint 0 / its holding angle) plus a uniform draw in
    +-centre_spread, in rad."""
    link_angle_max: float = field(default=1.15, metadata=NOT_A_FLAG)
    """"joint" mode: absolute link angles are clipped to +-link_angle_max (rad) so that no link
    passes the vertical, where gravity would flip it to the other side of its deadband."""
    joint_margin: float = field(default=0.06, metadata=NOT_A_FLAG)
    """"joint" mode: commanded joint angles stay joint_margin (rad) inside the limits; a command
    right at a stop lets the stop push the outer link off its cable (across the deadband)."""
    f_start_min: float = 0.02
    """Low end of the band's slow edge, in Hz."""
    f_start_max: float = 0.1
    """High end of the band's slow edge, in Hz."""
    f_end_min: float = 0.2
    """Low end of the band's fast edge, in Hz."""
    f_end_max: float = 0.4
    """High end of the band's fast edge, in Hz (at 0.5 Hz a few records already see a link leave its
    cable for a moment; at 0.6-0.8 Hz many do, see docs/sysid.md)."""
    ramp: float = field(default=1.5, metadata=NOT_A_FLAG)
    """Half-cosine fade-in from rest at the start of each record, in s."""
    hold: str = field(default="auto", metadata={"choices": HOLDS})
    """"joint" mode: which edge of its deadband each pulley holds its link on. "load": against the
    load (``holding_pulley_angles``), the side gravity keeps taken up; "acceleration": the edge that
    accelerates the link the way its target accelerates (link angle + backlash/2 while the target's
    speed rises, - backlash/2 while it falls), so every extreme of a link's speed sends its pulley
    across the deadband and each cable engages both edges (following the target's direction of
    motion instead lets the links coast into their stops far more often; "load" would leave every
    link on one edge of a deadband it floats in); "feedback": the pulleys follow the inverse deadband
    (``agents.classical.InverseDeadband``) from the measured link angles, which keeps each link on the
    edge that drives it and changes edges as the motion asks, the way the tasks are tracked (but the
    links then coast along their edges, and a replay of such data with inputs off by 1e-6 rad leaves
    the record by 10 cm within seconds: no free run can follow it, ``agents.sysid.predictability``);
    "auto": "load" under gravity, "acceleration" without it (each link then lands on the edge that
    takes it along its target, so its replay stays within mm at 1e-4 rad: docs/sysid.md)."""
    reversal_hysteresis: float = field(default=0.05, metadata=NOT_A_FLAG)
    """"acceleration" hold: a link target's speed must move this far (rad/s) back from its last
    extreme before its pulley changes edge, so that a target at constant speed does not flip the
    pulley back and forth."""
    flip_time: float = 1.0
    """"acceleration" hold: a pulley crosses the deadband along a raised-cosine S-curve lasting
    flip_time (s), so that it meets the link on the other edge with little speed of its own relative
    to it; a pulley crossing at its rate limit would strike the link hard enough to make its cable
    slip (cable_max_tension). Measured with the plant's replays at 1e-4 rad of input noise (10
    records of 8 s): flip_time 0.3 s gives a replay MSE of 2.3e-2 m^2, 0.6 s 1.4e-3, 1.0 s 6e-4."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("mode", "hold"):
                continue
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"ChirpConfig.{f.name} must be a finite number, got {v!r}")
        if self.n_records < 1 or int(self.n_records) != self.n_records:
            raise ValueError(f"ChirpConfig.n_records must be a positive integer, got {self.n_records!r}")
        if self.record_duration <= 0 or self.ramp < 0:
            raise ValueError("ChirpConfig.record_duration must be > 0 and ramp >= 0")
        if not 0 < self.amplitude_min <= self.amplitude_max:
            raise ValueError(f"need 0 < amplitude_min <= amplitude_max, got {self.amplitude_min}, {self.amplitude_max}")
        if not 0 < self.f_start_min <= self.f_start_max or not 0 < self.f_end_min <= self.f_end_max:
            raise ValueError("chirp bands need 0 < f_*_min <= f_*_max")
        if self.hold not in HOLDS:
            raise ValueError(f"ChirpConfig.hold must be one of {HOLDS}, got {self.hold!r}")
        if self.mode not in MODES:
            raise ValueError(f"ChirpConfig.mode must be 'joint' or 'pulley', got {self.mode!r}")
        if self.joint_margin < 0 or self.link_angle_max <= 0:
            raise ValueError("ChirpConfig.joint_margin must be >= 0 and link_angle_max > 0")
        if self.centre_spread < 0:
            raise ValueError(f"ChirpConfig.centre_spread must be >= 0, got {self.centre_spread}")


def chirp(t: np.ndarray, f0: float, f1: float, duration: float, phase: float) -> np.ndarray:
    """sin of a linear chirp: instantaneous frequency f0 -> f1 (Hz) linearly over duration (s)."""
    return np.sin(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t**2 / duration) + phase)


def soft_clip(x: np.ndarray, limit: float, knee: float = 0.7) -> np.ndarray:
    """Identity up to knee * limit, then a tanh that approaches +-limit with a continuous slope.

    A hard clip stops a link instantly, and a link moving up at a few rad/s then flies off its cable
    across the deadband (gravity decelerates it more slowly); the soft clip brakes it gradually.
    """
    x = np.asarray(x, dtype=float)
    a = knee * limit
    mag = np.abs(x)
    over = a + (limit - a) * np.tanh((mag - a) / (limit - a))
    return np.sign(x) * np.where(mag <= a, mag, over)


def chirp_inputs(config: ChirpConfig, params: ArmParams, rng: np.random.Generator) -> tuple[np.ndarray, list[dict]]:
    """Pulley commands (rad) for one record, shape (n_steps, 3), and the drawn settings per pulley;
    with the "feedback" hold, the absolute link angles and speeds to follow instead, (n_steps, 2, 3)."""
    dt = params.control_dt
    n = int(round(config.record_duration / dt))
    t = np.arange(1, n + 1) * dt
    ramp = np.ones(n) if config.ramp == 0 else 0.5 - 0.5 * np.cos(np.pi * np.clip(t / config.ramp, 0.0, 1.0))
    unit = params.joint_limit if config.mode == "joint" else math.pi / 2
    sig = np.empty((n, 3))
    drawn = []
    for i in range(3):
        f_slow = rng.uniform(config.f_start_min, config.f_start_max)
        f_fast = rng.uniform(config.f_end_min, config.f_end_max)
        rising = bool(rng.integers(2))
        f0, f1 = (f_slow, f_fast) if rising else (f_fast, f_slow)
        amp = rng.uniform(config.amplitude_min, config.amplitude_max) * unit
        centre = rng.uniform(-config.centre_spread, config.centre_spread)
        phase = rng.uniform(0, 2 * np.pi)
        sig[:, i] = ramp * (centre + amp * chirp(t, f0, f1, config.record_duration, phase))
        drawn.append({"f0": f0, "f1": f1, "amplitude": amp, "centre": centre, "phase": phase})
    if config.mode == "pulley":
        return holding_pulley_angles(np.zeros(3), params) + sig, drawn
    # joint mode: keep the pose inside the joint limits and every link below the vertical
    lim, phi_max = params.joint_limit - config.joint_margin, config.link_angle_max
    q = np.empty_like(sig)
    phi_prev = np.zeros(n)
    for i in range(3):
        phi = soft_clip(phi_prev + soft_clip(sig[:, i], lim), phi_max)
        q[:, i] = phi - phi_prev
        phi_prev = phi
    hold = hold_side(config, params)
    if hold == "load":
        return np.array([holding_pulley_angles(qk, params) for qk in q]), drawn
    phi = absolute_angles(q)
    speed = np.gradient(phi, dt, axis=0)
    if hold == "feedback":  # the link path and its speed; generate() closes the loop
        return np.stack([phi, speed], axis=1), drawn
    sides = edge_sides(speed, config.reversal_hysteresis)
    return phi + smooth_steps(sides, max(1, round(config.flip_time / dt))) * params.backlash / 2, drawn


def hold_side(config: ChirpConfig, params: ArmParams) -> str:
    """``config.hold`` resolved: "load" or "acceleration" ("auto" follows whether there is gravity)."""
    if config.hold != "auto":
        return config.hold
    return "load" if params.gravity > 0 else "acceleration"


def smooth_steps(signal: np.ndarray, n: int) -> np.ndarray:
    """Each column of ``signal`` (m, c) filtered causally by a raised-cosine window of n samples:
    a step becomes an S-curve of n samples with zero slope at both ends; before the first sample
    the signal is taken as its first value."""
    w = np.hanning(n + 2)[1:-1]
    w /= w.sum()
    padded = np.vstack([np.repeat(signal[:1], n - 1, axis=0), signal])
    return np.stack([np.convolve(padded[:, i], w, mode="valid") for i in range(signal.shape[1])], axis=1)


def edge_sides(signal: np.ndarray, hysteresis: float) -> np.ndarray:
    """+1 while each column of ``signal`` (n, m) rises, -1 while it falls, changing once it has moved
    ``hysteresis`` back from its last extreme; +1 to begin with (the edge the home pose is held on)."""
    out = np.empty_like(signal, dtype=float)
    for i in range(signal.shape[1]):
        side, extreme = 1.0, signal[0, i]
        for k, a in enumerate(signal[:, i]):
            if side * (a - extreme) > 0:
                extreme = a
            elif abs(a - extreme) > hysteresis:
                side, extreme = -side, a
            out[k, i] = side
    return out


@dataclass
class Dataset:
    """Recorded chirp experiments: each array is (n_samples, dim), records stacked in time order.

    ``record`` (n_samples,) says which record a sample belongs to; ``u`` are the pulley angles after
    each step (rad), ``y`` the end-effector position at the same instant (m). ``u0`` and ``y0``
    (n_records, 3/2) hold each record's initial rest state (before its first step).
    """

    u: np.ndarray
    y: np.ndarray
    record: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    extra: dict[str, np.ndarray]
    metadata: dict[str, Any]
    state0: dict[str, np.ndarray] = field(default_factory=dict)
    """Each record's rest state before its first step, per ``STATE_FIELDS`` name (n_records, dim);
    empty for datasets saved before it was recorded."""

    @property
    def n_records(self) -> int:
        return int(self.u0.shape[0])

    def records(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(u, y) of each record, each prefixed with its rest state (sample 0 is before step 1)."""
        out = []
        for r in range(self.n_records):
            m = self.record == r
            out.append((np.vstack([self.u0[r], self.u[m]]), np.vstack([self.y0[r], self.y[m]])))
        return out

    def save(self, path: str | Path) -> Path:
        """Write an .npz with every array and the metadata as JSON (key ``metadata``)."""
        path = Path(path)
        arrays = {"u": self.u, "y": self.y, "record": self.record, "u0": self.u0, "y0": self.y0}
        arrays.update({f"state_{k}": v for k, v in self.extra.items()})
        arrays.update({f"state0_{k}": v for k, v in self.state0.items()})
        np.savez_compressed(path, metadata=np.array(json.dumps(self.metadata)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read a dataset written by ``save``; a missing or malformed file raises naming it."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"dataset {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            metadata = json.loads(str(data.pop("metadata")))
            base = {k: data.pop(k) for k in ("u", "y", "record", "u0", "y0")}
        except (OSError, ValueError, KeyError) as e:
            raise ValueError(f"dataset {path} is not a cdra-gym sysid dataset: {e}") from e
        state0 = {k.removeprefix("state0_"): v for k, v in data.items() if k.startswith("state0_")}
        extra = {k.removeprefix("state_"): v for k, v in data.items() if k.startswith("state_")}
        return cls(**base, extra=extra, metadata=metadata, state0=state0)


def generate(
    config: ChirpConfig | None = None,
    params: ArmParams | None = None,
    seed: int = 0,
    progress: bool = True,
) -> Dataset:
    """Run ``config.n_records`` chirp records on the plant and return the dataset.

    Deterministic given (config, params, seed): the record r draws from
    ``np.random.default_rng([seed, r])``.
    """
    config = config or ChirpConfig()
    params = params or ArmParams()
    n_rec = int(config.n_records)
    n_steps = int(round(config.record_duration / params.control_dt))
    # every record on its own arm of one batch, stepped together (cdra_gym.physics.ArmBatch)
    inputs = [chirp_inputs(config, params, np.random.default_rng([seed, r])) for r in range(n_rec)]
    drawn_all = [drawn for _, drawn in inputs]
    commands = np.array([c for c, _ in inputs])
    batch = ArmBatch([params] * n_rec)
    u0, y0 = batch.pulley_angles, batch.ee_pos
    rest = {name: getattr(batch, name) for name in STATE_FIELDS}
    rows = {k: np.empty((n_rec, n_steps, 2 if k == "ee_pos" else 3)) for k in STATE_FIELDS}
    laws = [InverseDeadband(params) for _ in range(n_rec)] if commands.ndim == 4 else None
    bar = tqdm(total=n_rec * n_steps, desc="chirp data", unit="step", disable=not progress, leave=False)
    for k in range(n_steps):
        if laws is None:
            cmd = commands[:, k]
        else:
            q, qd, u, tension = batch.joint_angles, batch.joint_velocities, batch.pulley_angles, batch.cable_tension
            cmd = np.array([law.command(q[r], qd[r], u[r], tension[r], *commands[r, k]) for r, law in enumerate(laws)])
        batch.step(cmd)
        for name in STATE_FIELDS:
            rows[name][:, k] = getattr(batch, name)
        if k % 200 == 199:
            bar.update(200 * n_rec)
    bar.update((n_steps % 200) * n_rec)
    bar.close()
    cols = {name: list(rows[name]) for name in STATE_FIELDS}
    stacked = {k: np.vstack(v) for k, v in cols.items()}
    metadata = {
        "format": "cdra-gym sysid dataset v1",
        "arm_params": params.to_dict(),
        "excitation": {"kind": "linear chirp per pulley", **asdict(config)},
        "drawn": drawn_all,
        "seed": int(seed),
        "git_revision": git_revision(),
        "u": "pulley angles C, B, A after each control step (commanded, rate limited), rad",
        "y": "end-effector x, y at the same instant, m",
        "dt": params.control_dt,
    }
    return Dataset(
        u=stacked.pop("pulley_angles"),
        y=stacked.pop("ee_pos"),
        record=np.repeat(np.arange(n_rec), n_steps),
        u0=np.array(u0),
        y0=np.array(y0),
        extra=stacked,
        metadata=metadata,
        state0={k: np.array(v) for k, v in rest.items() if k not in ("ee_pos", "pulley_angles")},
    )


def edge_fractions(ds: Dataset) -> dict[str, list[float]]:
    """Per cable C, B, A, the fraction of samples engaged on each edge of its deadband: "minus"
    (link angle = pulley angle - backlash/2, the cable pulling the link counter-clockwise, tension
    > 0) and "plus" (link angle = pulley angle + backlash/2, tension < 0)."""
    t = ds.extra["cable_tension"]
    return {"minus": np.mean(t > 1e-6, axis=0).tolist(), "plus": np.mean(t < -1e-6, axis=0).tolist()}


def data_stats(ds: Dataset, params: ArmParams) -> dict:
    """Coverage and how static the data are (cables loaded, stops, the physics-only static map)."""
    phi = ds.u - params.backlash / 2
    q = np.diff(np.concatenate([np.zeros((len(phi), 1)), phi], axis=1), axis=1)
    err = (forward_kinematics(q, params) - ds.y) ** 2
    return {
        "n_samples": int(len(ds.u)),
        "u_min": ds.u.min(axis=0).tolist(),
        "u_max": ds.u.max(axis=0).tolist(),
        "y_min": ds.y.min(axis=0).tolist(),
        "y_max": ds.y.max(axis=0).tolist(),
        "slack_fraction": float(np.mean(np.any(np.abs(ds.extra["cable_tension"]) < 1e-6, axis=1))),
        "stop_fraction": float(np.mean(np.any(np.abs(ds.extra["joint_angles"]) > params.joint_limit - 1e-3, axis=1))),
        "physics_static_mse": float(np.mean(err)),
        "physics_static_mse_per_record": [float(np.mean(err[ds.record == r])) for r in range(ds.n_records)],
        "edge_fraction": edge_fractions(ds),
    }
