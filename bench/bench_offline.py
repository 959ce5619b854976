#!/usr/bin/env python3
"""Speed of the offline simulator (not a test: timings are printed, never asserted).

Prints

* the numba compile time (first calls, measured separately: by default the
  kernels are compiled into a fresh temporary cache so that the figure is
  the real compile time; ``--warm-cache`` uses the normal on-disk cache);
* the speed factor of one full-plant closed-loop run (simulated seconds per
  wall second, compile excluded);
* leg-seconds per wall second of the vectorised mode (``run_draws``,
  +-20 % parameter draws) for N = 1, 10, 100, 1000;
* a breakdown of where a control period's time goes (each kernel timed in a
  compiled loop of its own), and the machine's load average, since other
  processes on a 2-core machine change every figure.

Usage::

    PYTHONPATH=src/hipwalk_control:src/hipwalk_sim python bench/bench_offline.py
        [--duration 20] [--draw-duration 4] [--sizes 1,10,100,1000] [--warm-cache]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
for sub in ("src/hipwalk_control", "src/hipwalk_sim"):
    path = str(_HERE.parent / sub)
    if path not in sys.path:
        sys.path.insert(0, path)


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gait", default="average")
    p.add_argument("--duration", type=float, default=20.0, help="single run, simulated s")
    p.add_argument("--draw-duration", type=float, default=4.0,
                   help="simulated s per draw in the vectorised mode")
    p.add_argument("--sizes", default="1,10,100,1000", help="numbers of draws")
    p.add_argument("--repeats", type=int, default=3, help="best of this many (N < 1000)")
    p.add_argument("--warm-cache", action="store_true",
                   help="use the normal numba cache (compile time is then the load time)")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = _parse(argv)
    if not args.warm_cache:
        # Before numba is imported: compile into an empty cache.
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="hipwalk_bench_numba_")
    import numba
    import numpy as np

    from hipwalk_control.core.config import load_config
    from hipwalk_control.ros.config_location import config_dir
    from hipwalk_sim.core import closed_loop as cl
    from hipwalk_sim.core import draws as dr

    cfg = load_config(config_dir())
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    print(f"hipwalk offline bench: gait {args.gait}, plant step {cfg.sim.step_s} s, control "
          f"{cfg.control.rate_hz:g} Hz, numba {numba.__version__}, threads "
          f"{numba.get_num_threads()}, CPUs {os.cpu_count()}")
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")

    # --- compile time -------------------------------------------------------
    t0 = time.perf_counter()
    cl.run_closed_loop(cfg, args.gait, duration_s=0.01, settle_s=0.0)
    t_single = time.perf_counter() - t0
    t0 = time.perf_counter()
    dr.run_draws(cfg, dr.nominal_draws(cfg, 2), args.gait, duration_s=0.01, settle_s=0.0)
    t_many = time.perf_counter() - t0
    what = "cache load" if args.warm_cache else "compile"
    print(f"{what} (first call): single-run kernel {t_single:.2f} s, vectorised kernel "
          f"{t_many:.2f} s")

    # --- single full-plant run ------------------------------------------------
    best = float("inf")
    for _ in range(max(args.repeats, 1)):
        t0 = time.perf_counter()
        res = cl.run_closed_loop(cfg, args.gait, duration_s=args.duration)
        best = min(best, time.perf_counter() - t0)
    sim_s = res.options["duration_s"]
    print(f"single run: {sim_s:g} s simulated in {best:.3f} s wall -> speed factor "
          f"{sim_s / best:.0f}x real time (time series recorded, best of {args.repeats})")

    # --- vectorised mode ----------------------------------------------------------
    print(f"vectorised mode ({args.draw_duration:g} s per draw, +-20 % draws):")
    for n in sizes:
        draws = dr.draw_parameters(cfg, n, 0.2, seed=1)
        reps = 1 if n >= 1000 else max(args.repeats, 1)
        best = float("inf")
        cpu_best = float("inf")
        for _ in range(reps):
            c0 = time.process_time()
            t0 = time.perf_counter()
            m = dr.run_draws(cfg, draws, args.gait, duration_s=args.draw_duration)
            wall = time.perf_counter() - t0
            if wall < best:
                best, cpu_best = wall, time.process_time() - c0
        leg_s = n * args.draw_duration
        # CPU time of all threads: tells how much of the machine the run got
        # when other processes compete for the cores.
        print(f"  N = {n:5d}: {best:8.3f} s wall, {leg_s / best:8.0f} leg-s per wall-s; "
              f"{cpu_best / best:4.2f} cores busy, {leg_s / cpu_best:6.0f} leg-s per CPU-s "
              f"({int(np.sum(m['failed']))} failed)")

    # --- where the time goes ------------------------------------------------------
    _breakdown(cfg)
    _node_calls(cfg)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


def _breakdown(cfg) -> None:
    """Time each kernel of a control period in its own compiled loop (ns per call)."""
    import math

    import numba
    import numpy as np

    from hipwalk_control.core.cascade import (TRAJECTORY_STATE_SIZE, ForceParams, GaitArgs,
                                              SensorSample, TrajectoryParams, force_step,
                                              trajectory_step)
    from hipwalk_control.core.gaits import NO_RAMP
    from hipwalk_control.core.estimator import ESTIMATOR_STATE_SIZE
    from hipwalk_control.core.params import kernel_params
    from hipwalk_sim.core.plant import new_plant, plant_step
    from hipwalk_sim.core.sensors import sample_sensors

    rk, ak, sk = (kernel_params(cfg.robot), kernel_params(cfg.actuator), kernel_params(cfg.sim))
    tk, fk, ek = (kernel_params(cfg.trajectory), kernel_params(cfg.force),
                  kernel_params(cfg.estimator))
    snk = kernel_params(cfg.sensors)
    torque_limit, force_limit = float(cfg.limits.hip_torque_nm), float(cfg.limits.force_n)

    @numba.njit
    def plant_loop(n, state, hist, amp, rk, ak, sk):
        for i in range(n):
            plant_step(state, hist, amp * math.sin(i * 1e-2), rk, ak, sk)
            if abs(state[0]) > 0.3:  # keep the leg in range, open loop
                state[0] = 0.0
                state[2] = 0.0
        return state[0]

    @numba.njit
    def control_loop(n, rk, ak, tk, fk, ek, torque_limit, force_limit):
        e1 = np.zeros(TRAJECTORY_STATE_SIZE)
        e2 = np.zeros(ESTIMATOR_STATE_SIZE)
        sine = GaitArgs(0.3, 3.14, np.zeros(0))  # the gait's Fourier shape: none, the sine
        traj = TrajectoryParams(tk, rk, ek, ak, torque_limit)
        force = ForceParams(fk, ek, ak, force_limit)
        acc = 0.0
        for i in range(n):
            t = i * 1e-3
            sample = SensorSample(0.05 + 0.02 * math.sin(3.0 * t), -0.1, 3e5, 2e5)
            r = trajectory_step(e1, t, sample, 1e-3, sine, NO_RAMP, traj)
            f = force_step(e2, r[0], sample, 1e-3, force)
            acc += f[0]
        return acc

    @numba.njit
    def sensor_loop(n, state, snk, ak):
        acc = 0.0
        for i in range(n):
            r = sample_sensors(state, 0.1, -0.2, 0.3, 1e-9 * i, snk, ak, False)
            acc += r[0] + r[3]
        return acc

    def per_call(fn, n, *a):
        fn(10, *a)
        t0 = time.perf_counter()
        fn(n, *a)
        return (time.perf_counter() - t0) / n * 1e9

    n = 200_000
    state, hist = new_plant(cfg.robot, cfg.actuator, cfg.sim)
    closed = per_call(plant_loop, n, state, hist, 0.5 * cfg.actuator.spool_overlap_m, rk, ak, sk)
    state, hist = new_plant(cfg.robot, cfg.actuator, cfg.sim)
    opened = per_call(plant_loop, n, state, hist, 0.3 * cfg.actuator.spool_max_m, rk, ak, sk)
    ctrl = per_call(control_loop, n, rk, ak, tk, fk, ek, torque_limit, force_limit)
    sens = per_call(sensor_loop, n, state, snk, ak)
    n_sub = int(round(cfg.control.period_s / cfg.sim.step_s))
    period = n_sub * opened + ctrl + sens
    print("where a control period's time goes (each part timed alone, ns):")
    print(f"  plant RK4 step: {closed:6.0f} valve closed, {opened:6.0f} valve open; "
          f"{n_sub} steps per period -> {n_sub * opened:6.0f} ({100 * n_sub * opened / period:.0f} %)")
    print(f"  controllers (2 estimators, trajectory SMC, eq 29, force SMC): {ctrl:6.0f} "
          f"({100 * ctrl / period:.0f} %)")
    print(f"  sensors: {sens:6.0f};  sum {period:6.0f} ns per period = "
          f"{1e9 / period / 1e3:.0f}k periods/s = {1e9 / period * cfg.control.period_s:.0f} "
          "leg-s per wall-s per core (upper bound)")


def _node_calls(cfg) -> None:
    """A node's kernel calls from Python: through numba's dispatcher and ``specialised`` (us)."""
    import timeit

    from hipwalk_control.core.cascade import (SensorSample, force_params, force_step, gait_args,
                                              new_trajectory_state, trajectory_params,
                                              trajectory_step)
    from hipwalk_control.core.estimator import new_estimator_state
    from hipwalk_control.core.gaits import NO_RAMP, gait_kernel_args
    from hipwalk_control.core.kernel import specialised
    from hipwalk_control.core.params import kernel_params
    from hipwalk_sim.core.plant import new_plant, plant_advance

    sample = SensorSample(0.05, -0.1, 3e5, 2e5)
    state, hist = new_plant(cfg.robot, cfg.actuator, cfg.sim)
    n_sub = int(round(cfg.control.period_s / cfg.sim.step_s))
    calls = {
        "trajectory_step": (trajectory_step, (
            new_trajectory_state(), 0.1, sample, 1e-3,
            gait_args(*gait_kernel_args(cfg.gait, False)), NO_RAMP.copy(),
            trajectory_params(cfg))),
        "force_step": (force_step, (new_estimator_state(), 1.0, sample, 1e-3,
                                    force_params(cfg))),
        # The valve closed: the plant's own cost is then smallest beside the call's.
        "plant_advance": (plant_advance, (state, hist, 0.0, n_sub, kernel_params(cfg.robot),
                                          kernel_params(cfg.actuator), kernel_params(cfg.sim))),
    }
    print("a node's kernel call from Python (us per call, best of 5 x 20000):")
    for name, (function, args) in calls.items():
        fast = specialised(function, *args)
        times = [min(timeit.repeat(lambda f=f, a=args: f(*a), number=20_000, repeat=5)) / 20_000 * 1e6
                 for f in (function, fast)]
        print(f"  {name}: dispatcher {times[0]:6.2f}, specialised {times[1]:6.2f}")


if __name__ == "__main__":
    sys.exit(main())
