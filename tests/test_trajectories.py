"""The plant and the envs replay the recorded trajectories (tests/trajectories.py) bit for bit: every
control step's whole record has the digest it had at the revision that recorded it."""

from __future__ import annotations

import numpy as np
import pytest

from tests.trajectories import DATA, ENV_CASES, SIM_CASES, run_case


@pytest.mark.parametrize("name", [*SIM_CASES, *ENV_CASES])
def test_replays_the_recorded_trajectory_bit_for_bit(name):
    stored = np.load(DATA / f"{name}.npz")
    digests, ee = stored["digests"], stored["ee_pos"]
    n = 0
    for n, (digest, pos) in enumerate(run_case(name)):
        if digest != digests[n].tobytes():
            gap = np.abs(pos - ee[n]).max()
            pytest.fail(
                f"{name}: record {n} differs from the one recorded at {stored['revision']} "
                f"(end effector off by {gap:.3g} m; the first {n} records were equal)"
            )
    assert n + 1 == len(digests), f"{name}: {n + 1} records, {len(digests)} recorded"
