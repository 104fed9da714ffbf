"""The numerics' bounds across the parameter space (``ArmParams.step_numbers``): every parameter set
is either refused at construction with a ValueError that names what to change, or runs 20 s of
bang-bang and of random actions without diverging, with the chain whole and the joint stops hard.

The default tier runs the paper's arm and sets just inside each bound; the slow tier sweeps each
field alone over decades and in combinations (a heavy payload on light links, light links on a high
slip tension, soft and stiff cables, long and short links)."""

from __future__ import annotations

import itertools
import math
import re

import gymnasium as gym
import numpy as np
import pytest

import cdra_gym  # noqa: F401
from cdra_gym.envs.presets import WORLDS
from cdra_gym.physics import ArmParams, ArmSim, pulley_targets
from cdra_gym.physics.params import MAX_INERTIA_CHANGE, MAX_MASS_SENSITIVITY, MAX_TORQUE_TURN

DURATION = 20.0  # s: 4000 control steps at the default control_dt
DRIVES = ("bang", "random")
SWEEP_DRIVES = (*DRIVES, "square")
FLIP_S = (0.5, 0.45, 0.55)  # s between the jumps of each pulley's bang-bang target


def _targets(p: ArmParams, kind: str, state, n: int, rng: np.random.Generator) -> np.ndarray:
    """Pulley targets of control step n: "bang", each pulley's target jumping between
    +-pulley_range every FLIP_S seconds; "random", uniform random actions in rate mode; "square",
    tests/test_cables.py's bang-bang at the rate limit, sign(sin(n / (7 + 13 i))) in rate mode."""
    if kind == "bang":
        flips = [n // max(1, round(f / p.control_dt)) for f in FLIP_S]
        return np.array([(1.0 if (k + i) % 2 == 0 else -1.0) * p.pulley_range for i, k in enumerate(flips)])
    if kind == "square":
        action = np.sign(np.sin(n / (7 + 13 * np.arange(3))))
    else:
        action = rng.uniform(-1.0, 1.0, 3)
    return pulley_targets(action, "rate", state.pulley_angles, state.pulley_velocities, p)


def _run(p: ArmParams, kind: str, seed: int = 0) -> None:
    """DURATION of the drive: no divergence, consecutive links' ends within 1e-6 m of each other,
    every joint within its limit."""
    sim = ArmSim(p)
    state = sim.state()
    rng = np.random.default_rng(seed)
    for n in range(round(DURATION / p.control_dt)):
        try:
            state = sim.step(_targets(p, kind, state, n, rng))
        except FloatingPointError as err:
            pytest.fail(f"{kind}: {p.to_dict()} diverged at t={sim.time:.3f} s ({err.__class__.__name__})")
        ends = sim.pivot_positions()
        gap = float(np.linalg.norm(ends[1:, 0] - ends[:-1, 1], axis=1).max())
        assert gap < 1e-6, f"{kind}: chain open by {gap:.2e} m at t={state.time:.3f} s, {p.to_dict()}"
        worst = float(np.abs(state.joint_angles).max())
        assert worst <= p.joint_limit + 1e-9, f"{kind}: joint at {worst:.6f} rad at t={state.time:.3f} s, {p.to_dict()}"


def _refused_or_runs(fields: dict, drives: tuple[str, ...] = DRIVES) -> str:
    """'refused' (ValueError at construction, naming one of the fields) or 'ran' (every drive held)."""
    p = ArmParams(**fields)  # legal-looking: every field valid on its own
    try:
        ArmSim(p)
    except ValueError as err:
        assert str(err).startswith("ArmParams"), err
        assert any(name in str(err) for name in fields) or not fields, f"{fields}: {err}"
        return "refused"
    for kind in drives:
        _run(p, kind)
    return "ran"


# ---------------------------------------------------------------- the issue's four sets

ISSUE_CASES = [
    ({"payload_mass": 20.0}, "payload_mass"),
    ({"link_mass": 1e-4}, "link_mass"),
    ({"link_mass": 1e-6}, "link_mass"),
    ({"gravity": 1e6}, "gravity"),
]


@pytest.mark.parametrize(("fields", "name"), ISSUE_CASES, ids=[str(f) for f, _ in ISSUE_CASES])
def test_the_sets_that_diverged_are_refused_at_construction_naming_the_field(fields, name):
    """payload 20 kg, link_mass 1e-4 and 1e-6 kg and gravity 1e6 m/s^2, which diverged mid-episode
    (payload 20 kg: FloatingPointError at step 615 of random actions), are refused where the plant is
    built, by ArmSim, gym.make and a randomise box that reaches them; the message names the field."""
    p = ArmParams(**fields)
    with pytest.raises(ValueError, match=name):
        p.pymunk_steps  # noqa: B018
    with pytest.raises(ValueError, match=name):
        ArmSim(p)
    with pytest.raises(ValueError, match=name):
        gym.make("CDRA-Rhombus-v0", params=fields)
    ((field, value),) = fields.items()
    with pytest.raises(ValueError, match=name):
        gym.make("CDRA-Track-v0", randomize={field: tuple(sorted((getattr(ArmParams(), field), value)))})


def test_the_substeps_the_message_names_hold_the_light_links():
    """The torque-turn and inertia-change bounds fall with the step: the substeps the refusal of
    link_mass=1e-4 names give 20 s of both drives without divergence."""
    with pytest.raises(ValueError, match=r"raise substeps to (\d+)") as err:
        ArmSim(ArmParams(link_mass=1e-4))
    substeps = int(re.search(r"raise substeps to (\d+)", str(err.value)).group(1))
    assert 2 < substeps <= 40
    assert _refused_or_runs({"link_mass": 1e-4, "substeps": substeps}) == "ran"


# ---------------------------------------------------------------- what the project uses


def _damping(k: float, zeta: float, **fields: float) -> float:
    return 2.0 * zeta * math.sqrt(k * ArmParams(**fields).payload_link_moment)


def _project_sets() -> dict[str, dict]:
    sets = {"paper": {}, "payload 1 kg": {"payload_mass": 1.0}, "control_dt 0.01": {"control_dt": 0.01}}
    sets["cap 15 N"] = {"cable_max_tension": 15.0}
    for name, world in WORLDS.items():
        sets[name] = dict(world.params)
        box = world.randomize
        for corner in itertools.product(*((b[0], b[1]) for b in box.values())):
            sets[f"{name} {corner}"] = dict(zip(box, corner, strict=True))
    # tests/test_cables.py's step responses: a 1e7 N m cap that no stretch of the k = 1e6 cables
    # reaches (10 rad)
    for zeta in np.logspace(np.log10(0.05), np.log10(50.0), 13):
        sets[f"step k=1e6 zeta={zeta:.3g}"] = {
            "gravity": 0.0,
            "backlash": 0.0,
            "joint_damping": 0.0,
            "cable_max_tension": 1e8,
            "cable_stiffness": 1e6,
            "cable_damping": _damping(1e6, zeta),
        }
    return sets


@pytest.mark.parametrize(("name", "fields"), list(_project_sets().items()))
def test_the_parameter_sets_the_project_uses_are_accepted(name, fields):
    p = ArmParams(**fields)
    numbers = p.step_numbers()  # pymunk_steps inside: raises for a refused set
    assert numbers["torque_turn"] <= MAX_TORQUE_TURN
    assert numbers["inertia_change"] <= MAX_INERTIA_CHANGE
    assert numbers["mass_sensitivity"] <= MAX_MASS_SENSITIVITY


# ---------------------------------------------------------------- the sweep

INSIDE = {
    "paper": {},
    "light links (torque turn 0.95)": {"link_mass": 0.02},
    "payload 1.3 kg (inertia change 0.47)": {"payload_mass": 1.3},
    "gravity 1500 (torque turn 0.76)": {"gravity": 1500.0},
    "slip tension 2000 N (torque turn 0.76)": {"cable_max_tension": 2000.0},
    "payload 0.2 kg on 30 g links": {"link_mass": 0.03, "payload_mass": 0.2},
}
"""Sets just inside the bounds (the default tier)."""


@pytest.mark.parametrize("fields", list(INSIDE.values()), ids=list(INSIDE))
def test_sets_just_inside_the_bounds_run_without_diverging(fields):
    assert _refused_or_runs(fields) == "ran"


def _sweep() -> list[dict]:
    """Each field alone over decades, then combinations."""
    alone = {
        "link_mass": np.logspace(-6, 1, 8),
        "payload_mass": [0.0, *np.logspace(-2, 1.5, 8)],
        "gravity": [0.0, *np.logspace(-1, 6, 8)],
        "cable_stiffness": np.logspace(0, 6, 7),
        "cable_damping": np.logspace(0, 4, 5),
        "cable_max_tension": np.logspace(0, 7, 8),
        "link_length": np.logspace(-1.5, 0.5, 6),
        "joint_damping": [0.0, *np.logspace(-5, 1, 7)],
    }
    sets = [{name: float(v)} for name, values in alone.items() for v in values]
    pairs = [
        ("link_mass", (1e-3, 1e-2, 0.03, 0.1), "payload_mass", (0.01, 0.1, 1.0, 10.0)),
        ("link_mass", (1e-3, 1e-2, 0.1), "cable_max_tension", (10.0, 500.0, 1e4, 1e7)),
        ("gravity", (0.0, 9.81, 100.0, 1000.0), "payload_mass", (0.0, 0.5, 2.0)),
        ("cable_stiffness", (10.0, 1e3, 1e5), "cable_damping", (0.1, 10.0, 1e3)),
        ("link_length", (0.1, 0.4, 1.5), "payload_mass", (0.0, 0.3, 3.0)),
        ("joint_damping", (0.0, 0.02, 1.0), "link_mass", (1e-3, 1e-2, 0.1)),
        ("link_mass", (0.01, 0.1), "gravity", (100.0, 1e4)),
    ]
    for a, va, b, vb in pairs:
        sets += [{a: x, b: y} for x, y in itertools.product(va, vb)]
    sets += [
        {"link_mass": 0.01, "payload_mass": 0.1, "cable_max_tension": 1e4, "gravity": 100.0},
        {"link_mass": 0.03, "payload_mass": 0.3, "cable_stiffness": 50.0, "cable_damping": 0.05},
        {"payload_mass": 0.5, "cable_stiffness": 1e3, "cable_damping": 10.0, "backlash": math.pi / 2},
        {"link_mass": 0.05, "payload_mass": 0.5, "link_length": 0.2, "joint_damping": 0.0},
    ]
    return sets


SWEEP = _sweep()


@pytest.mark.slow
@pytest.mark.parametrize("fields", SWEEP, ids=[",".join(f"{k}={v:g}" for k, v in f.items()) for f in SWEEP])
def test_sweep_every_set_is_refused_or_runs(fields):
    _refused_or_runs(fields, SWEEP_DRIVES)


def test_the_sweep_refuses_some_sets_and_runs_the_others():
    """The sweep is not vacuous: it refuses a good share of its sets and runs the rest, a heavy
    payload on light links among both."""
    refused = [f for f in SWEEP if _is_refused(f)]
    assert 0.2 * len(SWEEP) < len(refused) < 0.8 * len(SWEEP)
    assert not _is_refused({"link_mass": 0.03, "payload_mass": 0.1})
    assert _is_refused({"link_mass": 1e-3, "payload_mass": 1.0})


def _is_refused(fields: dict) -> bool:
    try:
        ArmParams(**fields).pymunk_steps  # noqa: B018
    except ValueError:
        return True
    return False


_SLIPPING_STIFF = {
    "gravity": 0.0,
    "backlash": 0.0,
    "joint_damping": 0.0,
    "cable_max_tension": 1e7,
    "cable_stiffness": 1e6,
    "cable_damping": _damping(1e6, 50.0),
}
"""A k = 1e6 N m/rad cable at damping ratio 50 with a 1e6 N m cap, which it reaches only when a link
is held a radian from its pulley: at the default 2 pymunk steps it diverged at 3.2 s of bang-bang at
the rate limit while ``ArmParams.step_numbers`` left that rare slip out (before ``max_cable_stretch``)."""


def test_a_stiff_cable_that_can_slip_is_refused_at_construction_naming_the_slip_tension():
    with pytest.raises(ValueError, match=r"cable_max_tension.*raise substeps to (\d+)"):
        ArmSim(ArmParams(**_SLIPPING_STIFF))
    with pytest.raises(ValueError, match="cable_max_tension"):
        gym.make("CDRA-Rhombus-v0", params=_SLIPPING_STIFF)


@pytest.mark.slow
def test_the_substeps_the_refusal_names_hold_the_slipping_stiff_cable():
    """The substeps the refusal names give 20 s of every sweep drive without divergence, the chain
    whole and the stops hard, slips included (the square wave drives each cable to its cap)."""
    with pytest.raises(ValueError, match=r"raise substeps to (\d+)") as err:
        ArmSim(ArmParams(**_SLIPPING_STIFF))
    substeps = int(re.search(r"raise substeps to (\d+)", str(err.value)).group(1))
    assert _refused_or_runs({**_SLIPPING_STIFF, "substeps": substeps}, SWEEP_DRIVES) == "ran"
