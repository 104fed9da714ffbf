"""The compiled kernels' disk cache, kept in step with their sources.

numba caches each ``@numba.njit(cache=True)`` function together with the code of the functions it
calls, but checks only its own file for changes ("cache invalidation fails to recognize changes in
functions defined in a different file", numba's documentation): after an edit of the cable solve in
``cdra_gym/physics/kernels.py``, ``cdra_gym.envs._kernels.env_step`` would go on running the old one
from its cache while ``ArmSim`` ran the new one. So every kernel module ends with ``refresh(__name__)``:
where the cache of its functions was written from other kernel sources than today's (a stamp file
beside the cache holds their hash), the module's caches are flushed and the functions compile anew.

This reads two attributes numba does not document (a dispatcher's ``_cache`` and the cache's
``cache_path``/``flush``); ``refresh`` checks them and, where a numba release moved them, warns that
edited kernels need their cache deleted by hand instead of failing.
"""

from __future__ import annotations

import hashlib
import sys
import warnings
from functools import cache
from pathlib import Path

from numba.core.registry import CPUDispatcher

_PACKAGE = Path(__file__).resolve().parents[1]
SOURCES = ("physics/_chipmunk.py", "physics/actuation.py", "physics/kernels.py", "envs/_kernels.py")
"""Every file of the package whose functions are compiled, relative to the package."""


@cache
def source_stamp() -> str:
    """The hash of every kernel source (``SOURCES``): what a cache was compiled from."""
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (_PACKAGE / name).read_bytes() + b"\0")
    return digest.hexdigest()


def _cached_dispatchers(module: str) -> list:
    return [
        obj
        for obj in vars(sys.modules[module]).values()
        if isinstance(obj, CPUDispatcher)
        and obj.py_func.__module__ == module
        and getattr(obj, "_cache", None) is not None
        and type(obj._cache).__name__ != "NullCache"
    ]


def refresh(module: str) -> None:
    """Flush the disk cache of ``module``'s compiled functions where it was written from other kernel
    sources than today's, and stamp it with today's; call at the end of a kernel module."""
    dispatchers = _cached_dispatchers(module)
    if not dispatchers:
        return
    try:
        paths = {Path(d._cache.cache_path) for d in dispatchers}
        flushes = [d._cache.flush for d in dispatchers]
    except AttributeError as err:  # a numba release moved what this reads
        warnings.warn(
            f"cdra_gym cannot check numba's cache of {module} against the kernel sources ({err}); "
            "after editing a kernel, delete the cached *.nbi/*.nbc files (or set NUMBA_CACHE_DIR anew)",
            RuntimeWarning,
            stacklevel=2,
        )
        return
    stamp = source_stamp()
    for path in paths:
        file = path / f"{module}.sources"
        try:
            if file.is_file() and file.read_text() == stamp:
                continue
            for flush in flushes:
                flush()
            path.mkdir(parents=True, exist_ok=True)
            file.write_text(stamp)
        except OSError:  # a cache numba cannot write either: nothing is cached there
            continue
