"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from agents.rl.common import HYPERPARAMS


@pytest.fixture
def tiny_hyperparams(tmp_path: Path) -> Path:
    """A copy of agents/rl/hyperparams.yaml whose CDRA-Track-v0 references last 0.25 s (seconds of training)."""
    data = yaml.safe_load(HYPERPARAMS.read_text())
    data["CDRA-Track-v0"]["env_kwargs"]["duration"] = 0.25
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump(data))
    return path
