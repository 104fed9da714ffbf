"""Open-loop replay of the paper's references through the plant and both surrogates."""

from __future__ import annotations

import numpy as np

from agents.surrogates import DynamicSurrogate, StaticSurrogate
from agents.sysid.metrics import fit_metrics
from cdra_gym.physics import ArmParams, ArmSim, forward_kinematics, inverse_kinematics, path_holding_angles
from cdra_gym.tasks import PAPER_TASKS, TASKS

REFERENCES = {name: TASKS[name] for name in PAPER_TASKS}
"""The paper's tasks whose references the surrogates replay open loop (``cdra_gym.tasks``)."""
IK_TOLERANCE = 5e-5
"""m: a replay point is held to within 0.05 mm, far below the gaps reported (mm); near the stretched
pose (1.6, 0) damped least squares converges slowly, and a tighter tolerance costs seconds."""


def reference_pulley_angles(ref: np.ndarray, params: ArmParams) -> tuple[np.ndarray, np.ndarray, int]:
    """Joint angles (N, 3) and holding pulley angles (N, 3), in rad, for each point of ``ref``.

    IK is warm-started from the previous point (so the pose follows the path continuously), then
    started from home with more iterations; points on the reach boundary where neither converges
    to IK_TOLERANCE are moved 0.1 mm towards the first pivot, and their count is returned.
    """
    pivot = np.array([params.link_length, 0.0])
    nudged = 0

    def solve(xy: np.ndarray, q_prev: np.ndarray | None) -> np.ndarray:
        nonlocal nudged
        inward = xy - 1e-4 * (xy - pivot) / np.linalg.norm(xy - pivot)
        for q0, iterations in ((q_prev, 30), (None, 3000)):
            for target in (xy, inward):
                cand = inverse_kinematics(target, params, q0=q0, iterations=iterations, strict=False)
                if np.linalg.norm(forward_kinematics(cand, params) - target) <= IK_TOLERANCE:
                    nudged += int(target is inward)
                    return cand
        raise ValueError(f"reference point {xy.tolist()} is outside the workspace")

    q, u = path_holding_angles(ref, params, ik=solve)
    return q, u, nudged


def replay(
    name: str, params: ArmParams, static: StaticSurrogate, dynamic: DynamicSurrogate, steps: int | None = None
) -> dict[str, object]:
    """Drive the plant open loop with the holding angles of reference ``name`` (the plant applies
    its rate limit), and feed the same applied pulley angles to both surrogates (the dynamic one in
    free run from the rest state). Returns the traces and the gaps (metrics) between them."""
    ref = REFERENCES[name].reference(params)
    if steps is not None:
        ref = ref[: steps + 1]
    q, u_cmd, nudged = reference_pulley_angles(ref, params)
    sim = ArmSim(params, joint_angles=q[0], pulley_angles=u_cmd[0])
    s0 = sim.state()
    u = [s0.pulley_angles]
    y = [s0.ee_pos]
    for cmd in u_cmd[1:]:
        st = sim.step(cmd)
        u.append(st.pulley_angles)
        y.append(st.ee_pos)
    u, y = np.array(u), np.array(y)
    y_static = static.predict(u)
    k0 = dynamic.nb - 1
    hist_u = np.repeat(u[:1], k0, axis=0)  # at rest before the start
    y_dyn = np.vstack([y[:1], dynamic.simulate(np.repeat(y[:1], dynamic.na, axis=0), u[1:], hist_u)])
    rate_limited = int(np.sum(np.any(np.abs(np.diff(u_cmd, axis=0)) > params.pulley_rate_limit + 1e-12, axis=1)))
    return {
        "reference": ref,
        "u_command": u_cmd,
        "u": u,
        "plant": y,
        "static": y_static,
        "dynamic": y_dyn,
        "gaps": {
            "plant_vs_reference": fit_metrics(y, ref),
            "static_vs_plant": fit_metrics(y_static, y),
            "dynamic_vs_plant": fit_metrics(y_dyn, y),
            "static_vs_reference": fit_metrics(y_static, ref),
            "dynamic_vs_reference": fit_metrics(y_dyn, ref),
        },
        "ik_points_nudged": nudged,
        "rate_limited_steps": rate_limited,
        "u_range": [u_cmd.min(axis=0).tolist(), u_cmd.max(axis=0).tolist()],
    }
