"""Bench: the graph on the wall clock (realtime) and in lockstep; latency, jitter, CPU.

    python bench/bench_realtime.py                        # realtime, 1 and 2 legs, 30 s each
    python bench/bench_realtime.py --legs 2 --duration 10 --controllers shared
    python bench/bench_realtime.py --lockstep --duration 20   # lockstep throughput instead
    python bench/bench_realtime.py -p joint_state_divider:=1  # any parameter, to every node
    python bench/bench_realtime.py --legs 1 --executor single # rclpy's Python executor

Runs ``bringup --timing realtime`` (the sim node on the wall clock at the
control rate) with the controllers of each leg as two processes
(``--controllers separate``), one process per leg (``combined``) and
bringup's default, one process for every leg (``shared``), unless
``--controllers`` picks one, and prints, per leg, from the sim node's own timing record
(:class:`hipwalk_sim.core.timing.LoopTiming`, one process's monotonic clock, so
no cross-process clock is involved):

* control-period jitter: |interval between two published samples - period|;
* latency: sample published -> the valve command answering it received,
  which is the sensor stamp -> valve command latency (the sim stamps each
  sample when it publishes it);
* missed deadlines: commands that arrived after the next sample was
  published, plus samples never answered;

and, per process, the CPU used during the run (``/proc/<pid>/stat``,
utime + stime over the wall time, 100 % = one core). ``--lockstep`` prints
the lockstep throughput instead: simulated seconds per wall second between
the sim's first sample and its last. Nothing is asserted. Run with the
workspace sourced (``source scripts/env.sh``), on a quiet machine for
figures worth quoting; the load average is printed with every run.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Callable

from graph_processes import TAG_ENV, cpu_ticks, machine, tagged
from hipwalk_bringup.ros.bringup import CONTROLLER_LAYOUTS
from hipwalk_control.ros.runtime import EXECUTORS

ROOT = Path(__file__).resolve().parents[1]
BRINGUP = ROOT / "install" / "hipwalk_bringup" / "lib" / "hipwalk_bringup" / "bringup"
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime, stime


class CpuWatch(threading.Thread):
    """Samples the CPU time of the tagged processes until stopped.

    :meth:`mark` starts the measured interval (the sim starts simulating); the
    last sample before a process exits ends it.
    """

    def __init__(self, tag: str) -> None:
        super().__init__(daemon=True)
        self.tag = tag
        self.first: dict[int, tuple[float, float]] = {}
        self.last: dict[int, tuple[float, float]] = {}
        self.names: dict[int, str] = {}
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self._marked = False

    def _sample(self) -> None:
        with self._lock:
            marked = self._marked
        # Until the mark, look for the run's processes; from it on, read only theirs: a
        # scan reads every process's environ, ~1 ms of CPU on the loop's cores every
        # 0.1 s (a sched trace showed it delaying the loop's processes by that much).
        for pid, name in (dict(self.names) if marked else tagged(self.tag)).items():
            cpu = _cpu_s(pid)
            if cpu is None:
                continue
            with self._lock:
                self.names[pid] = name
                self.last[pid] = (time.monotonic(), cpu)
                if not self._marked:
                    self.first[pid] = self.last[pid]

    def mark(self) -> None:
        self._sample()
        with self._lock:
            self._marked = True

    def run(self) -> None:
        # The measuring thread yields to every other thread on the machine (SCHED_IDLE,
        # this thread only: bringup is started by the main thread).
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_IDLE, os.sched_param(0))
        while not self.stop.wait(0.1):
            self._sample()

    def table(self) -> dict[str, float]:
        """Process -> CPU share (% of one core) over the measured interval."""
        out = {}
        for pid, (t1, c1) in self.last.items():
            t0, c0 = self.first.get(pid, (t1, c1))
            if t1 > t0:
                out[self.names[pid]] = 100.0 * (c1 - c0) / (t1 - t0)
        return out

    def cpu_s(self) -> dict[str, float]:
        """Process -> CPU seconds used in the measured interval."""
        return {self.names[pid]: c1 - self.first.get(pid, (0.0, c1))[1]
                for pid, (_, c1) in self.last.items()}


def run(legs: int, duration_s: float, lockstep: bool, params: list[str],
        extra: list[str] | None = None, on_start: Callable[[], None] | None = None,
        environ: dict[str, str] | None = None) -> dict:
    """One bringup run: the sim's stats file, with CPU, load and steal figures added.

    ``on_start`` is called when the sim starts simulating (the measured interval
    begins); ``environ`` is added to bringup's environment. The result's
    ``processes`` maps each process id of the run to its name.
    """
    tag = uuid.uuid4().hex
    with tempfile.TemporaryDirectory() as folder:
        stats = Path(folder) / "stats.json"
        command = [str(BRINGUP), "--legs", str(legs), "--duration", str(duration_s),
                   "--timing", "lockstep" if lockstep else "realtime", "--quiet",
                   "-p", f"stats_file:={stats}", *(extra or [])]
        for item in params:
            command += ["-p", item]
        watch = CpuWatch(tag)
        watch.start()
        load = os.getloadavg()[0]
        steal_0, total_0 = cpu_ticks()
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, env={**os.environ, **(environ or {}), TAG_ENV: tag})
        output = []
        for line in process.stdout:  # bringup forwards its children's log lines
            output.append(line)
            if "controllers found: simulating" in line:
                watch.mark()  # CPU from here on is the run's, not start-up's
                if on_start is not None:
                    on_start()
        process.wait(timeout=60)
        steal_1, total_1 = cpu_ticks()
        watch.stop.set()
        watch.join()
        text = "".join(output)
        if process.returncode != 0 or not stats.is_file():
            sys.stderr.write(text[-5000:])
            raise SystemExit(f"bench: bringup exited with {process.returncode}")
        result = json.loads(stats.read_text())
    result["cpu_pct"] = watch.table()
    result["processes"] = dict(watch.names)
    samples = result["simulated_s"] * 1000.0
    result["cpu_ms_per_sample"] = {name: 1e3 * cpu / samples for name, cpu in watch.cpu_s().items()}
    result["load_before"] = load
    # Time the hypervisor gave the VM's CPUs to someone else: the noise no setting here moves.
    result["steal_pct"] = (100.0 * (steal_1 - steal_0) / (total_1 - total_0)
                           if total_1 > total_0 else float("nan"))
    # bringup's metrics table: one column per leg, in the sim's leg order.
    row = re.search(r"^\| RMS theta1 error after settling \(rad\) \| (.+) \|$", text,
                    re.MULTILINE)
    cells = [c.strip() for c in row.group(1).split("|")] if row else []
    result["rms_error_rad"] = {leg: cells[i] if i < len(cells) else "n/a"
                               for i, leg in enumerate(result["legs"])}
    return result


def print_result(legs: int, duration_s: float, lockstep: bool, result: dict) -> None:
    mode = "lockstep" if lockstep else "realtime"
    print(f"\n## {mode}, {legs} leg(s), {duration_s:g} s simulated "
          f"(load average before: {result['load_before']:.2f}; CPU steal during the run: "
          f"{result['steal_pct']:.1f} %)")
    if lockstep:
        print(f"throughput: {result.get('sim_s_per_wall_s', float('nan')):.3f} sim-s per wall-s")
    print("| leg | samples | latency p50 / p99 / max (ms) | jitter p50 / p99 / max (ms) | "
          "missed deadlines (%) | RMS theta1 error (rad) |")
    print("|---|---|---|---|---|---|")
    for leg, s in result["legs"].items():
        print(f"| {leg} | {int(s['samples'])} | {s['latency_ms_p50']:.3f} / "
              f"{s['latency_ms_p99']:.3f} / {s['latency_ms_max']:.2f} | {s['jitter_ms_p50']:.3f}"
              f" / {s['jitter_ms_p99']:.3f} / {s['jitter_ms_max']:.2f} | {s['missed_pct']:.2f} | "
              f"{result['rms_error_rad'][leg]} |")
    if not lockstep:
        print("longest period at (s into the run): " + ", ".join(
            f"{leg} {s['jitter_max_at_s']:.3f}" for leg, s in result["legs"].items()))
    print("CPU per process (% of one core): " + ", ".join(
        f"{name} {pct:.0f}" for name, pct in sorted(result["cpu_pct"].items())))
    # In lockstep every process handles every sample exactly once: CPU time per sample
    # is a cost that hardly depends on the machine's load (the wall-clock figures do).
    print("CPU per control period (ms): " + ", ".join(
        f"{name} {ms:.3f}" for name, ms in sorted(result["cpu_ms_per_sample"].items())))


def default_layouts(legs: int) -> list[str]:
    """Every ``--controllers`` layout that starts different processes for ``legs``."""
    return [layout for layout in CONTROLLER_LAYOUTS if legs > 1 or layout != "combined"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--legs", type=int, choices=(1, 2), action="append",
                        help="legs (repeatable; default 1 and 2)")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default 30)")
    parser.add_argument("--lockstep", action="store_true", help="lockstep throughput instead")
    parser.add_argument("--controllers", choices=CONTROLLER_LAYOUTS, action="append",
                        help="bringup --controllers (repeatable; default each layout, one leg "
                             "without combined: the same processes as shared)")
    parser.add_argument("--rt-priority", type=int, metavar="N",
                        help="bringup --rt-priority (default: control.realtime_priority)")
    parser.add_argument("--cpu-pinning", choices=("auto", "off"),
                        help="bringup --cpu-pinning (default: bringup's, auto)")
    parser.add_argument("--executor", choices=EXECUTORS,
                        help="bringup --executor (default: bringup's, events)")
    parser.add_argument("--cpu-latency", choices=("auto", "hold", "off"),
                        help="bringup --cpu-latency (default: bringup's, auto)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter forwarded by bringup to every node")
    options = parser.parse_args()
    print(f"# bench_realtime: {machine()}, {time.strftime('%Y-%m-%d %H:%M %Z')}")
    print(f"command: python bench/bench_realtime.py {' '.join(sys.argv[1:])}")
    for legs in options.legs or [1, 2]:
        for controllers in options.controllers or default_layouts(legs):
            print(f"--- controllers: {controllers}")
            extra = ["--controllers", controllers]
            if options.rt_priority is not None:
                extra += ["--rt-priority", str(options.rt_priority)]
            if options.cpu_pinning is not None:
                extra += ["--cpu-pinning", options.cpu_pinning]
            if options.executor is not None:
                extra += ["--executor", options.executor]
            if options.cpu_latency is not None:
                extra += ["--cpu-latency", options.cpu_latency]
            result = run(legs, options.duration, options.lockstep, options.param, extra)
            print_result(legs, options.duration, options.lockstep, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
