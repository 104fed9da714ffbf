"""The plant and the envs replay the recorded trajectories (tests/trajectories.py) bit for bit: every
control step's whole record has the digest it had at the revision that recorded it, and the reward
and the tracking error agree to 1e-12 (tests/trajectories.py says why those are numbers)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.trajectories import DATA, ENV_CASES, SIM_CASES, run_case


@pytest.mark.parametrize("name", [*SIM_CASES, *ENV_CASES])
def test_replays_the_recorded_trajectory_bit_for_bit(name):
    stored = np.load(DATA / f"{name}.npz")
    digests, ee, norms = stored["digests"], stored["ee_pos"], stored["norms"]
    n = 0
    for n, (digest, pos, norm) in enumerate(run_case(name)):
        if digest != digests[n].tobytes():
            gap = np.abs(pos - ee[n]).max()
            pytest.fail(
                f"{name}: record {n} differs from the one recorded at {stored['revision']} "
                f"(end effector off by {gap:.3g} m; the first {n} records were equal)"
            )
        assert np.allclose(norm, norms[n], rtol=1e-12, atol=1e-15), (
            f"{name}: record {n}: reward and norms {norm} against {norms[n]}"
        )
    assert n + 1 == len(digests), f"{name}: {n + 1} records, {len(digests)} recorded"
