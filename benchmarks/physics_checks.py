"""Measurements behind docs/physics.md: gravity against a horizontal arm, the step response of soft
and stiff cables, the pymunk steps the cables need, the energy balance under bang-bang actions with
a payload, and time-step convergence. Writes the measurements to docs/physics_measurements.json and
renders docs/physics_measurements.md from it (``--render-only``: from the JSON alone; ``--steps N``: a
smoke run, every run at most N control steps, as the stored protocol and the page say).

    python -m benchmarks.physics_checks [--out docs/physics_measurements.md] [--render-only] [--steps N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from tqdm import tqdm

import cdra_gym
from benchmarks import stored
from benchmarks.pages import page_path_problem
from benchmarks.reports.physics_measurements import render
from cdra_gym.physics import ArmParams, ArmSim, path_holding_angles
from cdra_gym.tasks import PAPER_TASKS, TASKS

SWEEP_AMPLITUDE = 0.6  # rad, pulley C about the home hold
SWEEP_STEPS = 2000
REFERENCE_SUBSTEPS = 8  # the time-step convergence compares with this many pymunk steps per control step
STEP_TARGET = 0.3  # rad, pulley C in the step response
STEP_STEPS = 400
STEP_CABLES = ((5.0, 0.05), (50.0, 0.1), (50.0, 1.0), (1e5, 1e3))  # (k N m/rad, c N m s/rad)
GRID_STIFFNESS = (1.0, 1e2, 1e4, 1e5, 1e6)  # N m/rad
GRID_DAMPING_RATIOS = (0.05, 0.3, 1.0, 5.0, 50.0)
GRID_STEPS = 50  # timed ArmSim steps per cell
BANG_BANG_STEPS = 4000
BANG_BANG_PAYLOADS = (0.0, 0.2, 1.0)  # kg


def backlash_sweep(gravity: float, amplitude: float = SWEEP_AMPLITUDE, steps: int = SWEEP_STEPS) -> tuple[float, float]:
    """Slow sweep of pulley C by +-amplitude about the home hold in ``steps`` control steps (at least
    5): (pulley-minus-link loop width in rad, distance in m between the end effector at the same
    pulley angle going down and going up)."""
    sim = ArmSim(ArmParams(gravity=gravity))
    u = sim.state().pulley_angles.copy()
    base = u[0]
    sweep = np.concatenate(
        [
            np.linspace(0, amplitude, steps // 5),
            np.linspace(amplitude, -amplitude, 2 * steps // 5),
            np.linspace(-amplitude, amplitude, 2 * steps // 5),
        ]
    )
    deflection, ee = [], []
    for x in sweep:
        u[0] = base + x
        s = sim.step(u)
        deflection.append(s.pulley_angles[0] - s.link_angles[0])
        ee.append(s.ee_pos)
    # the first fifth only takes up the backlash; after it, entries fifth and 3 fifth of the rest
    # are the pulley at its base angle going down and going up
    fifth = steps // 5
    d, e = np.array(deflection[fifth:]), np.array(ee[fifth:])
    return float(d.max() - d.min()), float(np.linalg.norm(e[fifth] - e[3 * fifth]))


def feedforward_run(reference: np.ndarray, params: ArmParams) -> np.ndarray:
    """End effector when the pulleys follow the holding angles of the reference's inverse kinematics."""
    sim = ArmSim(params)
    _, u = path_holding_angles(reference[1:], params, q0=np.zeros(3))
    return np.array([sim.step(uk).ee_pos for uk in u])


def step_response(stiffness: float, damping: float, steps: int = STEP_STEPS) -> tuple[float, float, int]:
    """Pulley C driven at the rate limit to 0.3 rad and held (position mode), no backlash, gravity or
    joint friction: link C's largest absolute angle (rad), its angle at the end, and how often its
    speed changed sign (the rings)."""
    p = ArmParams(backlash=0.0, gravity=0.0, joint_damping=0.0, cable_stiffness=stiffness, cable_damping=damping)
    sim = ArmSim(p, pulley_angles=np.zeros(3))
    target = np.array([STEP_TARGET, 0.0, 0.0])
    angles, speeds = [], []
    for _ in range(steps):
        s = sim.step(target)
        angles.append(s.link_angles[0])
        speeds.append(s.joint_velocities[0])
    signs = np.sign(np.array(speeds)[np.abs(speeds) > 1e-6])
    return float(max(angles)), float(angles[-1]), int(np.count_nonzero(np.diff(signs)))


def bang_bang_energy(payload: float, steps: int = BANG_BANG_STEPS) -> tuple[float, float]:
    """The issue's bang-bang actions in rate mode on CDRA-Rhombus-v0 (sign(sin(k / (7 + 13 i))) for
    joint i at step k): the largest joint speed (rad/s) and the largest excess of the mechanical
    energy over its start value plus the pulleys' work (J; <= 0 is the balance holding)."""
    import gymnasium as gym

    import cdra_gym  # noqa: F401

    env = gym.make("CDRA-Rhombus-v0", params={"payload_mass": payload}).unwrapped
    env.reset(seed=0)
    sim = env.sim
    e0 = sim.mechanical_energy()
    fastest, excess = 0.0, -np.inf
    for k in range(steps):
        a = np.sign(np.sin(k / (7 + 13 * np.arange(3))))
        _, _, _, _, info = env.step(a)
        fastest = max(fastest, float(np.abs(info["joint_velocities"]).max()))
        excess = max(excess, sim.mechanical_energy() - e0 - sim.pulley_work)
    return fastest, excess


def _pymunk_steps_grid(steps: int = GRID_STEPS) -> list[dict]:
    """ArmParams.pymunk_steps and the time of one ArmSim.step under random actions, across the
    stiffness and link A's damping ratio (the default arm, no payload)."""
    moment = ArmParams().payload_link_moment
    out = []
    for k in GRID_STIFFNESS:
        for zeta in GRID_DAMPING_RATIOS:
            p = ArmParams(cable_stiffness=k, cable_damping=2 * zeta * np.sqrt(k * moment))
            sim = ArmSim(p)
            rng = np.random.default_rng(0)
            t0 = time.perf_counter()
            for _ in range(steps):
                sim.step(sim.state().pulley_angles + rng.uniform(-1, 1, 3) * p.pulley_rate_limit)
            per_step = (time.perf_counter() - t0) / steps
            out.append(
                {"stiffness": k, "damping_ratio": zeta, "pymunk_steps": p.pymunk_steps, "step_ms": per_step * 1e3}
            )
    return out


def measure(substeps: list[int], steps: int | None = None) -> dict:
    """Every measurement of the page, with the protocol that backs it and the machine it ran on;
    ``steps`` caps every run (a smoke run; the protocol records the lengths that ran)."""
    from cdra_gym.provenance import git_revision

    def cap(n: int) -> int:
        return n if steps is None else min(n, steps)

    default = ArmParams()
    protocol = {
        "sweep_amplitude_rad": SWEEP_AMPLITUDE,
        "sweep_steps": cap(SWEEP_STEPS),
        "control_dt": default.control_dt,
        "reference_substeps": REFERENCE_SUBSTEPS,
        "step_target_rad": STEP_TARGET,
        "step_steps": cap(STEP_STEPS),
        "grid_steps": cap(GRID_STEPS),
        "bang_bang_steps": cap(BANG_BANG_STEPS),
    }
    if steps is not None:  # the whole references otherwise
        protocol["convergence_steps"] = steps
    data = {
        "git_revision": git_revision(),
        "cdra_gym": cdra_gym.__version__,
        "machine": stored.machine(),
        "protocol": protocol,
        "default": {"backlash": default.backlash, "pymunk_steps": default.pymunk_steps},
    }
    data["backlash_sweep"] = []
    for gravity in (default.gravity, 0.0):
        width, gap = backlash_sweep(gravity, steps=protocol["sweep_steps"])
        data["backlash_sweep"].append({"gravity": gravity, "loop_width_rad": width, "ee_gap_m": gap})
    data["convergence"] = []
    tasks = {name: TASKS[name].reference(ArmParams()) for name in PAPER_TASKS}
    tasks = {name: ref[: cap(len(ref) - 1) + 1] for name, ref in tasks.items()}
    for name, ref in tqdm(tasks.items(), desc="convergence"):
        fine = feedforward_run(ref, ArmParams(substeps=REFERENCE_SUBSTEPS))
        for sub in substeps:
            d = np.linalg.norm(feedforward_run(ref, ArmParams(substeps=sub)) - fine, axis=1) * 1e3
            data["convergence"].append(
                {
                    "task": name,
                    "substeps": sub,
                    "rms_mm": float(np.sqrt(np.mean(d**2))),
                    "p99_mm": float(np.percentile(d, 99)),
                    "max_mm": float(d.max()),
                }
            )
    data["step_response"] = []
    for k, c in STEP_CABLES:
        p = ArmParams(cable_stiffness=k, cable_damping=c)
        peak, end, rings = step_response(k, c, protocol["step_steps"])
        data["step_response"].append(
            {
                "stiffness": k,
                "damping": c,
                "damping_ratio": p.cable_damping_ratio,
                "pymunk_steps": p.pymunk_steps,
                "peak_rad": peak,
                "end_rad": end,
                "speed_reversals": rings,
            }
        )
    data["pymunk_steps"] = _pymunk_steps_grid(protocol["grid_steps"])
    data["bang_bang"] = []
    for payload in tqdm(BANG_BANG_PAYLOADS, desc="bang-bang"):
        fastest, excess = bang_bang_energy(payload, protocol["bang_bang_steps"])
        data["bang_bang"].append({"payload": payload, "largest_joint_speed": fastest, "largest_excess_j": excess})
    return data


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    stored.add_arguments(parser, "docs/physics_measurements.md")
    parser.add_argument(
        "--substeps",
        type=int,
        nargs="+",
        default=[1, 2, 4],
        help=f"substep counts compared against {REFERENCE_SUBSTEPS}",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="cap every run at this many control steps, >= 10 (a smoke run; default: the protocol's lengths)",
    )
    args = parser.parse_args(argv)
    for sub in args.substeps:
        try:
            ArmParams(substeps=sub).pymunk_steps  # noqa: B018 -- the step count a run would ask for is checked when read
        except ValueError as e:
            parser.error(f"--substeps {sub}: {e}")
    if args.steps is not None and args.steps < 10:  # the backlash sweep's five parts need two steps each
        parser.error(f"--steps must be >= 10, got {args.steps}")
    if (why := page_path_problem(args.out)) is not None:
        parser.error(f"--out {why}")
    if args.render_only and not args.out.with_suffix(".json").is_file():
        parser.error(f"--render-only: no {args.out.with_suffix('.json')} beside --out {args.out} to render from")
    return stored.write(args.out, lambda: measure(args.substeps, args.steps), render, args.render_only)


if __name__ == "__main__":
    main()
