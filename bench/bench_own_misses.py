"""Bench: the graph's missed deadlines against the machine's floor, measured in the same run.

    python bench/bench_own_misses.py --legs 1 --phase-s 25 --cycles 2
    python bench/bench_own_misses.py --legs 2 --phase-s 25 --cycles 3 --json out/own.json
    python bench/bench_own_misses.py --legs 1 --phase-s 10 --trace   # and each miss's cause
    python bench/bench_own_misses.py --legs 2 --trace --keep-trace out/trace  # raw traces kept

The host's stalls come and go, so a missed-deadline figure of the graph
means something only beside the floor measured in the same minutes. This
bench alternates, ``--cycles`` times, a floor phase and a graph phase of
``--phase-s`` seconds each:

* floor: ``bench_floor.py``'s loop (two processes, a Unix socket, no ROS)
  with the same legs, the control rate and SCHED_FIFO priority of the
  configuration (``control.rate_hz``, ``control.realtime_priority``), pinned
  as bringup pins, and an answer that spends ``--work-ms`` of CPU per sample:
  by default (``auto``) the controllers' CPU per sample and leg of the graph
  phase before it (for the first floor phase, of a short calibration run of
  the graph, not counted);
* graph: ``bringup --timing realtime`` with bringup's defaults (one
  controllers process, SCHED_FIFO, pinning, CPU wake-up latency held; the
  floor keeps its CPUs from halting as bringup does), run as
  ``bench_realtime.py`` runs it.

It prints, per cycle and leg, the graph's missed deadlines (%), the floor's,
and their difference, the **own misses** (percentage points: what the graph
misses beyond what the machine costs any loop of its shape), the latency
p50 / p99 / max of each, and the longest run of consecutive samples answered
late; then the same over every cycle (misses pooled, the largest maximum
and run, the median of the phases' p50 and p99), and the machine: load
average before each phase and the hypervisor's CPU steal during it.
``--json PATH`` writes the same figures. Nothing is asserted.

``--trace`` (root; tracefs, mounted if it is not): during each graph phase
the kernel's scheduler events are recorded (``bench/kernel_trace.py``) and
the graph's processes write their garbage collections into the same trace;
the sim writes every missed deadline (its ``missed_file`` parameter). Each
missed deadline's window runs from the late sample's publication to its
answer's arrival (from a period earlier when the sim caught up after a late
wake). It gets the first cause of these that holds:

1. ``Python GC``: a collection in a process on the loop's path (the sim, the
   controllers) overlapped the window by 0.1 ms or more (detail: process,
   generation);
2. threads on the loop's path waited 0.2 ms or more, summed, for a CPU: the
   cause is whoever ran on that CPU the longest meanwhile, the detail says
   ``<holder> ahead of <waiter>``, each as ``<process> <thread>`` (``main``:
   the process's first thread, which runs its executor; ``loop``: the sim's
   realtime loop; ``dds.udp``, ``dds.ev``: Fast DDS's receive and event
   threads; ``other thread``: Python's and rclpy's own):

   * ``a hipwalk thread held the CPU``: a thread of the sim, the controllers,
     bringup with its monitor, or the recorder (``controllers_node main
     ahead of controllers_node dds.udp``: the controllers were still busy
     when the next sample came in);
   * ``a DDS thread held the CPU``: a Fast DDS thread of a graph process;
   * ``outside the graph held the CPU``: another process or a kernel thread
     (named without its number: ``kworker``);
   * ``host: a thread waited on an idle CPU (vCPU not run)``: the CPU ran
     nothing, yet the woken thread did not run: the host did not run the
     vCPU (steal), or it woke slowly from idle;

   bringup's monitor and the recorder only listen, below the loop's priority:
   their waits are not counted, but they are named when they hold a CPU;
3. ``a page fault`` taken by a thread on the path in the window;
4. ``the sim's own sleep ended late (the floor's cause)``: the next sample
   followed within half a period, the sim catching up after its sleep ended
   late, and nothing above held it;
5. ``unattributed``: nothing waited for a CPU and nothing above: the loop's
   own work took that long, or the host did not run the vCPU while a thread
   of the graph was running (steal is invisible in a guest's trace).

The table gives each cause's share of the traced missed deadlines, and the
details within it. Read it beside the floor: the floor's misses are the sim's
late sleeps and the host; what the graph has on top of them are the rows
that name the graph. ``not in the trace``: the window lies outside the
recorded events (the trace starts when the sim starts simulating; a full
buffer is said). The trace costs CPU (every context switch is recorded): a
traced run misses somewhat more than an untraced one; quote figures from
untraced runs. Run with the workspace sourced (``source scripts/env.sh``),
as root for SCHED_FIFO, on a quiet machine for figures worth quoting.
"""
from __future__ import annotations

import collections
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import bench_floor
import bench_realtime
import kernel_trace
from graph_processes import bag_reception, longest_run, machine

import numpy as np

from hipwalk_control.core.cli import ArgumentParser
from hipwalk_control.core.config import load_config
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.ros.realtime import GC_TRACE_ENV, hold_cpu_wake_latency

#: Programs of the controllers (every --controllers layout): their CPU is the floor's work.
CONTROLLER_PROGRAMS = ("controllers_node", "trajectory_node", "force_node")
#: Trace buffer per CPU, KiB per second of a graph phase (a 2-leg run writes ~1 MiB/s per CPU).
TRACE_KB_PER_S = 2048
#: Detail rows shown per cause.
TOP_DETAILS = 5


def controllers_ms_per_sample(result: dict, legs: int) -> float:
    """The controllers' CPU per control period and leg in a graph run, ms."""
    total = sum(ms for name, ms in result["cpu_ms_per_sample"].items()
                if name.rsplit("/", 1)[-1] in CONTROLLER_PROGRAMS)
    return total / legs


def _leg_figures(summary: dict, late_run: int) -> dict:
    keys = ("samples", "missed_pct", "latency_ms_p50", "latency_ms_p99", "latency_ms_max")
    return {**{key: float(summary[key]) for key in keys}, "late_run_max": int(late_run)}


def floor_phase(legs: int, phase_s: float, rate_hz: float, priority: int, work_ms: float,
                pinning: bool, poll_idle: bool) -> dict:
    """One floor phase: per leg its figures, and the machine's."""
    load = os.getloadavg()[0]
    per_leg, r = bench_floor.run(phase_s, 1.0 / rate_hz, legs, priority, work_ms * 1e-3, pinning,
                                 poll_idle=poll_idle)
    if r["child_status"]:
        print(f"floor: answering process ended with status {int(r['child_status'])}",
              file=sys.stderr)
    return {"kind": "floor", "load_before": load, "steal_pct": r["steal_pct"], "work_ms": work_ms,
            "policy": r["policy"], "idle_cpus": r["idle_cpus"],
            "wake_late_ms_max": r["wake_late_ms_max"],
            "legs": [_leg_figures(s, int(s["late_run_max"])) for s in per_leg]}


def graph_phase(legs: int, phase_s: float, trace: kernel_trace.KernelTrace | None,
                keep: Path | None = None, cpu_latency: str = "auto", record: bool = False
                ) -> dict:
    """One graph phase (bringup --timing realtime, its defaults but ``--cpu-latency``); with
    ``trace``, each miss's cause; with ``record``, recorded (bringup ``--record``), and
    the recorder's reception counts per topic.

    With ``keep``, the sim's record of its missed deadlines (``missed.json``) and the
    raw trace (``trace.txt``) are moved into that folder (the bag is not kept).
    """
    with tempfile.TemporaryDirectory() as folder:
        missed_file = Path(folder) / "missed.json"
        environ = {GC_TRACE_ENV: str(trace.marker)} if trace is not None else None
        bag = Path(folder) / "bags" / "phase"
        recording = ["--record", str(bag.parent), "--bag-name", bag.name] if record else []
        try:
            result = bench_realtime.run(legs, phase_s, False, [f"missed_file:={missed_file}"],
                                        extra=["--cpu-latency", cpu_latency, *recording],
                                        on_start=trace.start if trace is not None else None,
                                        environ=environ)
        finally:
            if trace is not None:
                trace.stop()
        missed = json.loads(missed_file.read_text())
        phase = {"kind": "graph", "load_before": result["load_before"],
                 "steal_pct": result["steal_pct"],
                 "controllers_ms_per_sample": controllers_ms_per_sample(result, legs),
                 "cpu_ms_per_sample": result["cpu_ms_per_sample"],
                 "leg_names": list(result["legs"]),
                 "legs": [_leg_figures(summary, longest_run([m[0] for m in missed["legs"][leg]]))
                          for leg, summary in result["legs"].items()]}
        if record:
            phase["reception"] = bag_reception(bag)
            shutil.rmtree(bag.parent)
        if trace is not None:
            phase["trace_lost_events"] = trace.lost()
            text = Path(folder) / "trace.txt"
            trace.save(text)
            phase["misses"] = traced_causes(kernel_trace.parse(text), result["processes"],
                                            missed)
            phase["processes"] = {str(pid): name for pid, name in result["processes"].items()}
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            for kept in Path(folder).iterdir():
                shutil.move(kept, keep / kept.name)
    return phase


def traced_causes(trace: kernel_trace.Trace, processes: dict[int, str], missed: dict) -> list[dict]:
    """Each missed deadline of a graph phase with its cause (:func:`kernel_trace.classify`)."""
    graph = kernel_trace.Graph(processes=processes, loop_tid=int(missed["loop_tid"]))
    out = []
    for leg, entries in missed["legs"].items():
        for sequence, published_s, next_s, answered_s in entries:
            cause, detail = kernel_trace.classify(trace, graph, published_s, next_s, answered_s,
                                                  missed["period_s"])
            late_ms = (answered_s - next_s) * 1e3 if next_s is not None else float("nan")
            out.append({"leg": leg, "sequence": sequence, "late_ms": late_ms, "cause": cause,
                        "detail": detail})
    return out


def _latency(leg: dict) -> str:
    return f"{leg['latency_ms_p50']:.3f} / {leg['latency_ms_p99']:.3f} / {leg['latency_ms_max']:.2f}"


def _row(label: str, leg_name: str, graph: dict, floor: dict) -> str:
    own = graph["missed_pct"] - floor["missed_pct"]
    return (f"| {label} | {leg_name} | {graph['missed_pct']:.3f} | {floor['missed_pct']:.3f} | "
            f"{own:+.3f} | {_latency(graph)} | {_latency(floor)} | {graph['late_run_max']} / "
            f"{floor['late_run_max']} |")


def pooled(phases: list[dict], leg: int) -> dict:
    """One leg over phases: misses pooled by samples, largest max and run, median p50 / p99."""
    legs = [p["legs"][leg] for p in phases]
    samples = sum(x["samples"] for x in legs)
    missed = sum(x["missed_pct"] * x["samples"] / 100.0 for x in legs)
    return {"samples": samples, "missed_pct": 100.0 * missed / samples if samples else float("nan"),
            "latency_ms_p50": float(np.median([x["latency_ms_p50"] for x in legs])),
            "latency_ms_p99": float(np.median([x["latency_ms_p99"] for x in legs])),
            "latency_ms_max": max(x["latency_ms_max"] for x in legs),
            "late_run_max": max(x["late_run_max"] for x in legs)}


def cause_table(misses: list[dict]) -> list[dict]:
    """Causes with their count and share of ``misses`` (%), each with its details."""
    total = len(misses)
    by_cause = collections.Counter(m["cause"] for m in misses)
    out = []
    for cause, count in by_cause.most_common():
        details = collections.Counter(m["detail"] for m in misses if m["cause"] == cause)
        out.append({"cause": cause, "count": count, "share_pct": 100.0 * count / total,
                    "details": [{"detail": d, "count": c, "share_pct": 100.0 * c / total}
                                for d, c in details.most_common() if d]})
    return out


def print_summary(cycles: list[tuple[dict, dict]]) -> dict:
    """The tables over every cycle; returns the pooled figures (per leg name)."""
    names = cycles[0][1]["leg_names"]
    print("\n| cycle | leg | graph missed (%) | floor missed (%) | own misses (pp) | "
          "graph latency p50 / p99 / max (ms) | floor latency p50 / p99 / max (ms) | "
          "longest late run graph / floor (samples) |")
    print("|---|---|---|---|---|---|---|---|")
    for i, (floor, graph) in enumerate(cycles, 1):
        for leg, name in enumerate(names):
            print(_row(str(i), name, graph["legs"][leg], floor["legs"][leg]))
    total = {}
    for leg, name in enumerate(names):
        g = pooled([graph for _, graph in cycles], leg)
        f = pooled([floor for floor, _ in cycles], leg)
        total[name] = {"graph": g, "floor": f, "own_misses_pp": g["missed_pct"] - f["missed_pct"]}
        print(_row("all", name, g, f))
    print("machine: " + "; ".join(
        f"cycle {i} floor load {floor['load_before']:.2f} steal {floor['steal_pct']:.2f} %, "
        f"graph load {graph['load_before']:.2f} steal {graph['steal_pct']:.2f} %"
        for i, (floor, graph) in enumerate(cycles, 1)))
    print("floor answer work (ms per sample): " + ", ".join(
        f"{floor['work_ms']:.3f}" for floor, _ in cycles) + "; the graph's controllers: " + ", ".join(
        f"{graph['controllers_ms_per_sample']:.3f}" for _, graph in cycles))
    return total


def print_causes(table: list[dict], traced: int, lost: int) -> None:
    print(f"\n## causes of the graph's {traced} missed deadline(s) (kernel trace"
          f"{f'; {lost} events lost to a full buffer' if lost else ''})")
    print("| cause | detail | missed deadlines | share (%) |")
    print("|---|---|---|---|")
    for row in table:
        print(f"| {row['cause']} | all | {row['count']} | {row['share_pct']:.1f} |")
        for d in row["details"][:TOP_DETAILS]:
            print(f"| | {d['detail']} | {d['count']} | {d['share_pct']:.1f} |")


def parse_args(argv: list[str]) -> tuple:
    parser = ArgumentParser(prog="bench_own_misses", description=__doc__.splitlines()[0])
    parser.add_argument("--legs", type=int, choices=(1, 2), default=1, help="legs (default 1)")
    parser.add_argument("--phase-s", type=float, default=25.0,
                        help="seconds per floor and per graph phase (default 25)")
    parser.add_argument("--cycles", type=int, default=2,
                        help="floor + graph cycles (default 2)")
    parser.add_argument("--work-ms", default="auto",
                        help="floor: CPU per sample, ms, or auto: the controllers' (default auto)")
    parser.add_argument("--calibrate-s", type=float, default=5.0,
                        help="with --work-ms auto: the calibration graph run, s (default 5)")
    parser.add_argument("--trace", action="store_true",
                        help="trace the kernel's scheduler in the graph phases: each miss's cause")
    parser.add_argument("--keep-trace", type=Path, metavar="DIR",
                        help="with --trace: keep each graph phase's raw trace and the sim's record "
                             "of its misses in DIR/cycle<N>/")
    parser.add_argument("--cpu-latency", choices=("auto", "hold"), default="auto",
                        help="bringup's --cpu-latency for the graph, and the same for the floor "
                             "(default auto; hold: the wake-up latency request only, no pollers)")
    parser.add_argument("--record", action="store_true",
                        help="record every graph phase (bringup --record, into a temporary "
                             "folder) and print the recorder's messages lost in transport")
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the figures here too")
    options = parser.parse_args(argv)
    for name, value in (("--phase-s", options.phase_s), ("--calibrate-s", options.calibrate_s)):
        if not (value > 0.0 and math.isfinite(value)):
            parser.error(f"{name} must be a number > 0, got {value:g}")
    if options.cycles < 1:
        parser.error(f"--cycles must be >= 1, got {options.cycles}")
    if options.work_ms != "auto":
        try:
            options.work_ms = float(options.work_ms)
        except ValueError:
            parser.error(f"--work-ms must be a number of ms or auto, got {options.work_ms!r}")
        if not (options.work_ms >= 0.0 and math.isfinite(options.work_ms)):
            parser.error(f"--work-ms must be a number >= 0, got {options.work_ms:g}")
    if options.keep_trace is not None and not options.trace:
        parser.error("--keep-trace needs --trace")
    if options.json is not None and not os.access(options.json.parent.resolve(), os.W_OK):
        parser.error(f"--json: cannot write into {options.json.parent}")
    return parser, options


def main(argv: list[str] | None = None) -> int:
    parser, options = parse_args(sys.argv[1:] if argv is None else argv)
    if not bench_realtime.BRINGUP.is_file():
        parser.error(f"no {bench_realtime.BRINGUP} (colcon build --symlink-install first)")
    config = load_config(config_dir())
    rate_hz, priority = config.control.rate_hz, config.control.realtime_priority
    pinning = (os.cpu_count() or 1) >= 2  # bringup's --cpu-pinning auto
    trace = None
    if options.trace:
        trace = kernel_trace.KernelTrace(f"hipwalk_bench_{os.getpid()}",
                                         max(8192, int(TRACE_KB_PER_S * options.phase_s)))
        try:
            events = trace.open()
        except kernel_trace.TraceUnavailable as exc:
            parser.error(f"--trace: {exc}")
    signal.signal(signal.SIGINT, signal.default_int_handler)
    print(f"# bench_own_misses: {machine()}, {time.strftime('%Y-%m-%d %H:%M %Z')}")
    print(f"command: python bench/bench_own_misses.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"# {options.legs} leg(s), {options.cycles} cycle(s) of floor {options.phase_s:g} s + "
          f"graph {options.phase_s:g} s, {rate_hz:g} Hz, SCHED_FIFO {priority}, "
          f"{'pinned' if pinning else 'unpinned'}"
          + (f"; tracing {', '.join(events)}" if trace is not None else ""))
    fd, held = hold_cpu_wake_latency(0)
    print(f"# {held}")
    # As bringup's --cpu-latency auto: with the request held, idle CPUs kept from halting.
    poll_idle = fd is not None and options.cpu_latency == "auto"
    cycles: list[tuple[dict, dict]] = []
    work_ms = options.work_ms
    try:
        if work_ms == "auto":
            calibration = bench_realtime.run(options.legs, options.calibrate_s, False, [],
                                             extra=["--cpu-latency", options.cpu_latency])
            work_ms = controllers_ms_per_sample(calibration, options.legs)
            print(f"calibration ({options.calibrate_s:g} s of the graph, not counted): the "
                  f"controllers' CPU {work_ms:.3f} ms per sample and leg", flush=True)
        for cycle in range(1, options.cycles + 1):
            floor = floor_phase(options.legs, options.phase_s, rate_hz, priority, work_ms, pinning,
                                poll_idle=poll_idle)
            print(f"cycle {cycle} floor: missed " + ", ".join(
                f"{leg['missed_pct']:.3f} %" for leg in floor["legs"])
                + f" (work {work_ms:.3f} ms, load {floor['load_before']:.2f}, steal "
                f"{floor['steal_pct']:.2f} %; {floor['idle_cpus']})", flush=True)
            graph = graph_phase(options.legs, options.phase_s, trace,
                                options.keep_trace / f"cycle{cycle}" if options.keep_trace else None,
                                options.cpu_latency, options.record)
            print(f"cycle {cycle} graph: missed " + ", ".join(
                f"{leg['missed_pct']:.3f} %" for leg in graph["legs"])
                + f" (load {graph['load_before']:.2f}, steal {graph['steal_pct']:.2f} %)",
                flush=True)
            if options.record:
                reception = graph["reception"]
                print(f"cycle {cycle} recorded: "
                      f"{sum(r['received'] for r in reception.values())} messages on "
                      f"{len(reception)} topics, "
                      f"{sum(r['lost_between'] for r in reception.values())} lost in transport",
                      flush=True)
            cycles.append((floor, graph))
            if options.work_ms == "auto":
                work_ms = graph["controllers_ms_per_sample"]
    except KeyboardInterrupt:
        return 130
    finally:
        if fd is not None:
            os.close(fd)
        if trace is not None:
            trace.close()
    total = print_summary(cycles)
    out = {"machine": machine(), "legs": options.legs, "phase_s": options.phase_s,
           "rate_hz": rate_hz, "realtime_priority": priority,
           "cycles": [{"floor": f, "graph": g} for f, g in cycles], "all": total}
    if trace is not None:
        misses = [m for _, graph in cycles for m in graph["misses"]]
        table = cause_table(misses)
        lost = sum(graph["trace_lost_events"] for _, graph in cycles)
        print_causes(table, len(misses), lost)
        out["causes"] = table
        out["trace_lost_events"] = lost
    if options.json is not None:
        options.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"figures written to {options.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
