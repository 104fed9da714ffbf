"""Shared test fixtures."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from agents.rl.common import recipe_file


def tiny_recipe_file(tmp: Path, algo: str, **changes: Any) -> Path:
    """A copy of agents/rl/hyperparams/<algo>.yml whose CDRA-Track-v0 entry trains 2 envs on 0.25 s
    references (seconds of training), with ``changes`` to that entry (``env_kwargs`` merged)."""
    data = yaml.safe_load(recipe_file(algo).read_text())
    entry = data["CDRA-Track-v0"]
    entry["env_kwargs"] = {**entry["env_kwargs"], "duration": 0.25, **changes.pop("env_kwargs", {})}
    entry.update(n_envs=2, **changes)
    path = tmp / f"{algo}.yml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def tiny_hyperparams(tmp_path: Path) -> Callable[..., Path]:
    """``tiny_hyperparams(algo, **changes)``: ``tiny_recipe_file`` in the test's tmp_path."""
    return lambda algo, **changes: tiny_recipe_file(tmp_path, algo, **changes)


@pytest.fixture
def break_agent(monkeypatch: pytest.MonkeyPatch) -> Callable[[str, str], None]:
    """``break_agent(name, message)``: from then on a leaderboard job making the agent ``name``
    raises RuntimeError(message) (a job that fails); every other agent is made as before."""
    import benchmarks.jobs as jobs

    def break_(name: str, message: str) -> None:
        real = jobs._make_agent

        def broken(job):
            if job["agent"] == name:
                raise RuntimeError(message)
            return real(job)

        monkeypatch.setattr(jobs, "_make_agent", broken)

    return break_
