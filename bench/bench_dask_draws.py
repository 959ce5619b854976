#!/usr/bin/env python3
"""Draws per second through Dask against in-process ``run_draws`` (not a test: printed only).

The same N plant draws (+-20 %, knee stop drawn) of one gait, run
``--repeats`` times by each engine in turn (in-process, Dask, in-process,
...), so that a change of the machine's load shows in both. The Dask
cluster is a ``LocalCluster`` of ``--workers`` single-threaded processes
(:class:`hipwalk_sim.tools.draw_runners.DaskRunner`), started and warmed
before the clock runs; in-process is numba's threads over the draws. Also
prints the load average before and after, since other processes on a
2-core machine change every figure.

Usage::

    source scripts/env.sh
    python bench/bench_dask_draws.py [--draws 1000] [--gait brisk] [--duration 10]
        [--repeats 3] [--workers 2]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--draws", type=int, default=1000)
    p.add_argument("--gait", default="brisk")
    p.add_argument("--controller", default="hybrid")
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--workers", type=int, default=os.cpu_count())
    args = p.parse_args()

    from hipwalk_control.core.config import load_config
    from hipwalk_control.ros.config_location import config_dir
    from hipwalk_sim.core import draws as dr
    from hipwalk_sim.tools.draw_runners import DaskRunner, InProcessRunner

    cfg = load_config(config_dir(), {"trajectory.controller": args.controller})
    draws = dr.draw_parameters(cfg, args.draws, seed=7)
    draws.update(dr.draw_knee_stops(cfg, args.draws, seed=7))
    options = dict(gait=args.gait, duration_s=args.duration, settle_s=2.0, seed=7)
    print(f"load average before: {os.getloadavg()}")
    local = InProcessRunner()
    local.run(cfg, dr.nominal_draws(cfg, 2), {**options, "duration_s": 0.01})  # compile
    started = time.perf_counter()
    dask = DaskRunner(cfg, workers=args.workers)
    print(f"Dask cluster of {dask.workers} workers started and warm in "
          f"{time.perf_counter() - started:.1f} s")
    rates: dict[str, list[float]] = {"in-process": [], "dask": []}
    results = {}
    try:
        for _ in range(args.repeats):
            for name, runner in (("in-process", local), ("dask", dask)):
                start = time.perf_counter()
                results[name] = runner.run(cfg, draws, options)
                rates[name].append(args.draws / (time.perf_counter() - start))
    finally:
        dask.close()
    same = all(np.array_equal(results["dask"][k], results["in-process"][k], equal_nan=True)
               for k in results["dask"])
    print(f"{args.draws} draws of {args.gait} ({args.controller}), {args.duration:g} s each; "
          f"the two engines' metrics equal draw for draw: {same}")
    for name, values in rates.items():
        print(f"  {name:>10}: {statistics.median(values):8.2f} draws/s (median of "
              f"{len(values)}: {', '.join(f'{v:.2f}' for v in values)})")
    overhead = statistics.median(rates["in-process"]) / statistics.median(rates["dask"]) - 1.0
    print(f"  Dask overhead against in-process: {100 * overhead:+.1f} % (medians)")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
