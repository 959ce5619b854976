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
from typing import Any, Callable

import numba
from numba.core.dispatcher import Dispatcher
from numba.extending import overload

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


def specialised(function: Callable, *example_args: Any) -> Callable:
    """The compiled code of ``function`` for the Numba types of ``example_args``.

    A kernel called through its dispatcher first types every argument,
    element by element for the parameter tuples: a ``cascade.trajectory_step``
    call then costs 12.5 us against 1.5 us without (bench/bench_offline.py,
    "a node's kernel call"). The code this returns skips the typing and runs
    the same machine code. It unboxes
    what it is given as the types it was compiled for, unchecked, so call it
    only with arguments of the example's types (the same arrays and parameter
    tuples; floats where the example has floats): a node takes it anew
    whenever it rebuilds its parameter tuples.

    Parameters
    ----------
    function : numba dispatcher (a :data:`kernel`) or plain function
        With ``NUMBA_DISABLE_JIT=1`` the kernels are plain functions, returned as they are.
    *example_args
        One call's arguments; compiled (or loaded from the cache) if not yet.

    Returns
    -------
    callable
        Takes the same arguments as ``function`` and returns what it returns.
    """
    if not isinstance(function, Dispatcher):
        return function
    return function.compile(tuple(function.typeof_pyval(arg) for arg in example_args))


# ----------------------------------------------------------------------------
# The one fixed-step integrator
# ----------------------------------------------------------------------------

def _generated_tuple_impl(name: str, args: str, element: str, size: int) -> Callable:
    # Source of a function returning a tuple of ``size`` elements, element i being
    # ``element`` with {i}: numba builds no tuple from a loop, so it is written out.
    body = "".join(element.format(i=i) + ", " for i in range(size))
    namespace: dict[str, Any] = {}
    exec(f"def {name}({args}):\n    return ({body})\n", namespace)  # noqa: S102
    return namespace[name]


def axpy(x, a: float, y):
    """x + a y elementwise, for a tuple (a tuple back) or an ndarray (an ndarray back)."""
    if isinstance(x, tuple):
        return tuple([xi + a * yi for xi, yi in zip(x, y)])
    return x + a * y


def rk4_combine(x, h6: float, k1, k2, k3, k4):
    """x + h6 (k1 + 2 k2 + 2 k3 + k4) elementwise (tuple or ndarray, as :func:`axpy`)."""
    if isinstance(x, tuple):
        return tuple([xi + h6 * (a + 2.0 * b + 2.0 * c + d)
                      for xi, a, b, c, d in zip(x, k1, k2, k3, k4)])
    return x + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@overload(axpy)
def _axpy_overload(x, a, y):
    if isinstance(x, numba.types.BaseTuple):
        return _generated_tuple_impl("axpy", "x, a, y", "x[{i}] + a * y[{i}]", len(x))
    return lambda x, a, y: x + a * y


@overload(rk4_combine)
def _rk4_combine_overload(x, h6, k1, k2, k3, k4):
    if isinstance(x, numba.types.BaseTuple):
        return _generated_tuple_impl(
            "rk4_combine", "x, h6, k1, k2, k3, k4",
            "x[{i}] + h6 * (k1[{i}] + 2.0 * k2[{i}] + 2.0 * k3[{i}] + k4[{i}])", len(x))
    return lambda x, h6, k1, k2, k3, k4: x + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_integrator(rhs: Callable) -> Callable:
    """The classic Runge-Kutta (RK4) step of x' = rhs(x, u, params), compiled.

    The model's right-hand side is one function of (state, input,
    parameters), as a nonlinear system of python-control
    (``control.nlsys``, ``updfcn(t, x, u, params)``; the models here are
    autonomous, so without t), and this is the one integrator of the
    project: the plant (:func:`hipwalk_sim.core.plant.plant_step`) and the
    tests' reference models step with it. The right-hand side is bound when
    the step is made, not passed at each call: numba cannot cache a kernel
    that receives a kernel of the plant's parameter types as an argument.

    Parameters
    ----------
    rhs : kernel
        ``rhs(x, u, params) -> dx/dt`` (same type as ``x``), a compiled
        kernel, or a plain Python function (then the step is not compiled).

    Returns
    -------
    kernel
        ``step(x, u_start, u_mid, u_end, params, h_s) -> x(t + h)``: ``x`` a
        tuple of float (a tuple back) or an ndarray (a new ndarray back);
        the input at t, t + h/2 (stages 2 and 3) and t + h (a zero-order
        hold passes one value thrice); ``params`` handed to ``rhs``
        unchanged; the step ``h_s`` in s. The result is
        x + h/6 (k1 + 2 k2 + 2 k3 + k4), in that formula's operation order.
    """

    def rk4_step(x, u_start, u_mid, u_end, params, h_s: float):
        hh = 0.5 * h_s
        k1 = rhs(x, u_start, params)
        k2 = rhs(axpy(x, hh, k1), u_mid, params)
        k3 = rhs(axpy(x, hh, k2), u_mid, params)
        k4 = rhs(axpy(x, h_s, k3), u_end, params)
        return rk4_combine(x, h_s / 6.0, k1, k2, k3, k4)

    # A plain Python rhs (a test's reference model) runs the same step uncompiled.
    return kernel(rk4_step) if isinstance(rhs, Dispatcher) else rk4_step
