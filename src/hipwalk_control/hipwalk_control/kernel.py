"""The one place that decides how numeric kernels are compiled.

The physics and control laws are scalar functions of floats and of the flat
parameter tuples of :func:`hipwalk_control.params.kernel_params`. They are
compiled with numba because the closed loop runs a 1 kHz controller over a
plant integrated at several kHz: in interpreted Python a simulated second
costs about a wall second, compiled it costs milliseconds (measured in
bench/bench_offline.py). ``NUMBA_DISABLE_JIT=1`` runs the very same functions
as plain Python, e.g. for debugging.
"""
from __future__ import annotations

import numba

# cache=True keeps compiled code between processes (numba's on-disk cache,
# invalidated when the source changes); fastmath stays off so that results
# are IEEE-exact and reproducible between the offline simulator and the nodes.
kernel = numba.njit(cache=True, nogil=True)
parallel_kernel = numba.njit(cache=True, nogil=True, parallel=True)
prange = numba.prange
