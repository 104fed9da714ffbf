"""The compiled kernels' disk cache follows their sources (``cdra_gym.physics._jitcache``): numba alone
would keep a caller's cached copy of a callee edited in another file."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from cdra_gym.physics import _jitcache

_MODULE = textwrap.dedent(
    """
    import numba
    from cdra_gym.physics import _jitcache

    @numba.njit(cache=True)
    def answer(x):
        return x + 1

    _jitcache.refresh(__name__)
    """
)
_RUN = (
    "import json, jitprobe; jitprobe.answer(1); "
    "print(json.dumps({k: len(v) for k, v in jitprobe.answer.stats._asdict().items() if k in ('cache_hits', 'cache_misses')}))"
)


def _run(where: Path) -> dict[str, int]:
    out = subprocess.run(
        [sys.executable, "-c", _RUN], cwd=where, capture_output=True, text=True, check=True, env=None
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_every_kernel_module_cache_is_stamped_with_todays_sources():
    import cdra_gym.envs._kernels  # noqa: F401  (imports every kernel module)

    for name in (
        "cdra_gym.physics._chipmunk",
        "cdra_gym.physics.actuation",
        "cdra_gym.physics.kernels",
        "cdra_gym.envs._kernels",
    ):
        paths = {Path(d._cache.cache_path) for d in _jitcache._cached_dispatchers(name)}
        assert paths, f"{name} has no cached kernels"
        for path in paths:
            assert (path / f"{name}.sources").read_text() == _jitcache.source_stamp()


def test_a_cache_written_from_other_kernel_sources_is_flushed_and_compiled_anew(tmp_path):
    (tmp_path / "jitprobe.py").write_text(_MODULE)
    first, second = _run(tmp_path), _run(tmp_path)
    assert first == {"cache_hits": 0, "cache_misses": 1}
    assert second == {"cache_hits": 1, "cache_misses": 0}
    (stamp,) = tmp_path.glob("__pycache__/jitprobe.sources")
    stamp.write_text("a cache compiled from an older cable solve")
    assert _run(tmp_path) == {"cache_hits": 0, "cache_misses": 1}
    assert stamp.read_text() == _jitcache.source_stamp()
    assert _run(tmp_path) == {"cache_hits": 1, "cache_misses": 0}
