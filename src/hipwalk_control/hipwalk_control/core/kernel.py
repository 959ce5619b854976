"""The one place that decides how numeric kernels are compiled.

The physics and control laws are scalar functions of floats and of the flat
parameter tuples of :func:`hipwalk_control.core.params.kernel_params`. They are
compiled with numba because the closed loop runs a 1 kHz controller over a
plant integrated at several kHz: in interpreted Python a simulated second
costs about a wall second, compiled it costs milliseconds (measured in
bench/bench_offline.py). ``NUMBA_DISABLE_JIT=1`` runs the very same functions
as plain Python, e.g. for debugging.

Cache: compiled code is kept on disk between processes (numba's
``cache=True``). Numba invalidates a cached function only when *its own*
file changes, not when a kernel it calls (in another file) does, so a stale
cache would silently run old physics. The cache folder is therefore keyed by
a fingerprint of every kernel source file of the project: any change starts
a fresh cache.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

import numba

KERNEL_PACKAGES = ("hipwalk_control", "hipwalk_sim")


def source_fingerprint() -> str:
    """Hash of the Python sources of :data:`KERNEL_PACKAGES` (16 hex digits)."""
    digest = hashlib.sha256()
    for package in KERNEL_PACKAGES:
        spec = importlib.util.find_spec(package)
        if spec is None or not spec.submodule_search_locations:
            continue
        root = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> str:
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "hipwalk", "numba")
    return os.path.join(base, source_fingerprint())


# Set before any kernel is decorated (every kernel module imports this one).
numba.config.CACHE_DIR = _cache_dir()

# fastmath stays off so that results are IEEE-exact and reproducible between
# the offline simulator and the nodes.
kernel = numba.njit(cache=True, nogil=True)
parallel_kernel = numba.njit(cache=True, nogil=True, parallel=True)
prange = numba.prange
