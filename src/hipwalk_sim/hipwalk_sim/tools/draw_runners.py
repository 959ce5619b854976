"""Where a batch of plant draws runs: one interface, its engines side by side.

A runner takes a configuration and N draws (:func:`hipwalk_sim.core.draws.run_draws`'
arguments) and returns the same per-draw metrics, whichever engine ran
them: :class:`InProcessRunner` calls ``run_draws`` here (numba's threads
over the draws), :class:`DaskRunner` cuts the draws into chunks and runs
them as tasks on a Dask cluster (a ``LocalCluster`` of this machine, or an
existing scheduler of several). Each draw is an independent closed loop
sharing the sensor-noise sequence, so the chunking changes no number:
a Dask run equals the in-process run draw for draw, with any number of
workers.
"""
from __future__ import annotations

import logging
import math
import os
from typing import Callable, Protocol

import numpy as np

from hipwalk_control.core.cli import first_line
from hipwalk_control.core.params import Config

#: Called with the number of draws just finished.
Progress = Callable[[int], None]


class RunnerError(Exception):
    """A runner cannot start (one line: e.g. an unreachable scheduler)."""


class DrawRunner(Protocol):
    """Runs plant draws; ``workers`` says how many run at once."""

    workers: int

    def run(self, cfg: Config, draws: dict[str, np.ndarray], options: dict,
            progress: Progress | None = None) -> dict[str, np.ndarray]:
        """``run_draws(cfg, draws, **options)``' metrics, one array of N per metric."""

    def close(self) -> None:
        """Release the engine."""


def _draw_count(draws: dict[str, np.ndarray]) -> int:
    return int(np.asarray(next(iter(draws.values()))).size)


class InProcessRunner:
    """``run_draws`` in this process, on numba's threads (one per core)."""

    def __init__(self) -> None:
        import numba

        self.workers = int(numba.get_num_threads())

    def run(self, cfg: Config, draws: dict[str, np.ndarray], options: dict,
            progress: Progress | None = None) -> dict[str, np.ndarray]:
        from hipwalk_sim.core.draws import run_draws

        metrics = run_draws(cfg, draws, **options)
        if progress is not None:
            progress(_draw_count(draws))
        return metrics

    def close(self) -> None:
        pass


def _run_chunk(cfg: Config, draws: dict[str, np.ndarray], options: dict) -> dict[str, np.ndarray]:
    """One task: a chunk of draws on one worker thread (the worker's other threads,
    if any, run other chunks)."""
    import numba

    from hipwalk_sim.core.draws import run_draws

    numba.set_num_threads(1)
    return run_draws(cfg, draws, **options)


def _warm_kernels(cfg: Config) -> None:
    """Compile (or load from numba's cache) the closed loop's kernels on a worker."""
    from hipwalk_sim.core.draws import nominal_draws

    _run_chunk(cfg, nominal_draws(cfg, 1), {"duration_s": 0.01, "settle_s": 0.0})


class DaskRunner:
    """Draws in chunks on a Dask cluster; the kernels are compiled on each worker at its start.

    Parameters
    ----------
    cfg : Config
        The configuration whose kernels are warmed on each worker.
    scheduler : str, optional
        Address of an existing scheduler (``tcp://host:8786``); without, a
        ``LocalCluster`` of ``workers`` single-threaded processes is started.
    workers : int, optional
        Workers of the local cluster (default: one per core).
    connect_timeout_s : float
        How long to try to reach ``scheduler``, s.
    chunks_per_thread : int
        Chunks per worker thread of a batch: more balance the load (draws
        differ in cost), fewer cost less in scheduling.
    """

    def __init__(self, cfg: Config, scheduler: str | None = None, workers: int | None = None,
                 connect_timeout_s: float = 10.0, chunks_per_thread: int = 4) -> None:
        from distributed import Client, LocalCluster
        from distributed.diagnostics.plugin import WorkerPlugin

        class WarmKernels(WorkerPlugin):
            name = "hipwalk-warm-kernels"

            def __init__(self, config: Config) -> None:
                self.config = config

            def setup(self, worker) -> None:
                _warm_kernels(self.config)

        self._cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout=f"{connect_timeout_s}s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise RunnerError(f"cannot reach the Dask scheduler at {scheduler} within "
                                  f"{connect_timeout_s:g} s: {first_line(exc)}") from None
        else:
            count = int(workers or os.cpu_count() or 1)
            self._cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self._cluster)
        self.address = self.client.scheduler.address
        self.client.register_plugin(WarmKernels(cfg))
        self.workers = max(1, sum(self.client.nthreads().values()))
        self._chunks_per_thread = int(chunks_per_thread)

    def run(self, cfg: Config, draws: dict[str, np.ndarray], options: dict,
            progress: Progress | None = None) -> dict[str, np.ndarray]:
        from distributed import as_completed

        n = _draw_count(draws)
        size = max(1, math.ceil(n / (self._chunks_per_thread * self.workers)))
        bounds = [(start, min(n, start + size)) for start in range(0, n, size)]
        futures = {}
        for start, stop in bounds:
            chunk = {name: np.asarray(values)[start:stop] for name, values in draws.items()}
            futures[self.client.submit(_run_chunk, cfg, chunk, options, pure=False)] = start
        parts: dict[int, dict[str, np.ndarray]] = {}
        for future in as_completed(list(futures)):
            part = future.result()
            parts[futures[future]] = part
            if progress is not None:
                progress(int(next(iter(part.values())).size))
        ordered = [parts[start] for start, _ in bounds]
        return {name: np.concatenate([part[name] for part in ordered]) for name in ordered[0]}

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
