"""Bench: what this machine allows a 1 kHz loop of two Python processes, without ROS.

    python bench/bench_floor.py                    # normal scheduler, then SCHED_FIFO 50; 30 s each
    python bench/bench_floor.py --rt-priority 0 --duration 60
    python bench/bench_floor.py --work-ms 0.25     # each answer takes 0.25 ms of CPU
    python bench/bench_floor.py --legs 2           # two samples a period, answered in turn

The realtime graph's missed deadlines (``bench_realtime.py``) include what
the machine itself costs a loop: timers that fire late, a vCPU the host does
not run. This bench measures that floor with the graph's own shape and
bookkeeping but nothing of ROS:

* a "sim" process on CPU 0 publishes a sample per leg every period the way
  ``SimNode._run_realtime`` does (sleep to the next period's time, send),
  and a thread of it receives the answers;
* an "answer" process on CPU 1 (both legs' controllers in one process, as
  bringup's default) takes each sample in turn, spends ``--work-ms`` of CPU
  on it (the controllers' share), and answers it;
* the samples go over a Unix socket pair, which costs microseconds where
  DDS costs tens of them;
* both processes pin, hold ``/dev/cpu_dma_latency`` (under SCHED_FIFO, without
  a cpuidle driver: a SCHED_IDLE poller per CPU) and take SCHED_FIFO as
  bringup does, with the same functions (``hipwalk_control.ros.realtime``), and
  the sim keeps :class:`hipwalk_sim.core.timing.LoopTiming`, so "missed" means
  what it means in ``bench_realtime.py``: the answer arrived after the next
  sample was sent, or never.

It prints, per scheduler, the missed share, the latency percentiles, how
late the sim's sleeps ended (the timer and the host, before any of the
loop's own work; the longest is the longest stall), how many ended more
than a period late, and the hypervisor's CPU steal. A Python graph of
this shape on this machine is not expected to miss fewer than this.
Nothing is asserted. Run with the workspace sourced
(``source scripts/env.sh``) and nothing else running.
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import struct
import sys
import threading
import time

from graph_processes import cpu_ticks, longest_run, machine

import numpy as np

from hipwalk_control.ros.realtime import (hold_cpu_wake_latency, poll_idle_cpus,
                                          set_cpu_affinity, set_realtime_priority, stop_polling)
from hipwalk_sim.core.timing import LoopTiming

#: One sample or answer on the socket: its leg and its sequence number.
SAMPLE = struct.Struct("<iq")
#: Sequence number that ends the answering process.
END = -1
#: How late a sleep may end before it counts as a stall of the machine (s):
#: a whole period, so the next sample is late however fast the answer.
STALL_S = 1e-3


def busy(seconds: float) -> None:
    """Spend ``seconds`` of CPU (a stand-in for the controllers' work)."""
    until = time.perf_counter() + seconds
    while time.perf_counter() < until:
        pass


def answer(sock: socket.socket, cpu: int | None, priority: int, work_s: float) -> None:
    """The answering process: every sample back, after ``work_s`` of CPU."""
    if cpu is not None:
        set_cpu_affinity({cpu})
    set_realtime_priority(priority)
    while True:
        data = sock.recv(SAMPLE.size)
        if len(data) < SAMPLE.size or SAMPLE.unpack(data)[1] == END:
            return
        if work_s > 0.0:
            busy(work_s)
        sock.sendall(data)


def run(duration_s: float, period_s: float, legs: int, priority: int, work_s: float,
        pinning: bool, poll_idle: bool = False
        ) -> tuple[list[dict[str, float]], dict[str, float | str]]:
    """One loop of ``duration_s``: each leg's LoopTiming summary, and the sleeps' lateness.

    ``poll_idle``: under SCHED_FIFO, keep the CPUs from halting as bringup does
    with its wake-up latency held (``realtime.poll_idle_cpus``: only on a kernel
    without a cpuidle driver).

    Each leg's summary also holds ``late_run_max``, the longest run of consecutive
    samples answered late (samples never answered are only in ``missed_pct``).
    """
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    child = os.fork()
    if child == 0:  # the answering process
        ours.close()
        code = 0
        try:
            answer(theirs, 1 if pinning else None, priority, work_s)
        except BaseException:  # noqa: BLE001 - a child must never return into the bench
            code = 1
        os._exit(code)
    theirs.close()
    timings = [LoopTiming() for _ in range(legs)]
    late_sequences: list[list[int]] = [[] for _ in range(legs)]
    lock = threading.Lock()
    cpus = os.sched_getaffinity(0)
    if pinning:
        set_cpu_affinity({0})
    policy = set_realtime_priority(priority)  # before the receiving thread: it inherits it

    def receive() -> None:
        while True:
            data = ours.recv(SAMPLE.size)
            if len(data) < SAMPLE.size:
                return
            now = time.monotonic()
            leg, sequence = SAMPLE.unpack(data)
            with lock:
                missed = timings[leg].missed
                timings[leg].answered(sequence, now)
                if timings[leg].missed > missed:
                    late_sequences[leg].append(sequence)

    receiver = threading.Thread(target=receive, daemon=True)
    receiver.start()
    pollers: list[int] = []
    idle_cpus = "idle CPUs left to the system"
    if poll_idle and priority:
        pollers, idle_cpus = poll_idle_cpus(sorted(cpus))
    late_s = []
    steal_0, total_0 = cpu_ticks()
    sequence = 0
    next_time = time.monotonic()
    end_time = next_time + duration_s
    try:
        while next_time < end_time:
            now = time.monotonic()
            for leg, timing in enumerate(timings):  # back to back, as the sim's legs
                with lock:
                    timing.published(sequence, now)
                ours.sendall(SAMPLE.pack(leg, sequence))
            sequence += 1
            next_time += period_s
            delay = next_time - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
                late_s.append(time.monotonic() - next_time)
            elif delay < -10 * period_s:
                next_time = time.monotonic()  # as the sim: do not try to catch up
        time.sleep(0.05)  # the last answer
    finally:
        stop_polling(pollers)
        try:
            ours.sendall(SAMPLE.pack(0, END))
        except OSError:
            pass
        ours.shutdown(socket.SHUT_RDWR)
        _, status = os.waitpid(child, 0)
        receiver.join(timeout=1.0)
        ours.close()
        if priority:  # the next run starts from the normal scheduler
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.sched_setaffinity(0, cpus)  # and on every CPU (what a bringup started next sees)
    steal_1, total_1 = cpu_ticks()
    with lock:
        summaries = [timing.summary(period_s) for timing in timings]
    for summary, late in zip(summaries, late_sequences):
        summary["late_run_max"] = float(longest_run(late))
    late = np.array(late_s) * 1e3
    out: dict[str, float | str] = {"policy": policy, "idle_cpus": idle_cpus}
    out["child_status"] = float(status)
    out["wake_late_ms_p50"] = float(np.percentile(late, 50))
    out["wake_late_ms_p99"] = float(np.percentile(late, 99))
    out["wake_late_ms_max"] = float(late.max())
    out["stalls"] = float(np.count_nonzero(late > STALL_S * 1e3))
    out["stalled_periods"] = float(np.sum(np.floor(late[late > STALL_S * 1e3])))
    out["steal_pct"] = (100.0 * (steal_1 - steal_0) / (total_1 - total_0)
                        if total_1 > total_0 else float("nan"))
    return summaries, out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="seconds per run (default 30)")
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz (default 1000)")
    parser.add_argument("--rt-priority", type=int, action="append", metavar="N",
                        help="SCHED_FIFO priority, 0 for the normal scheduler; repeatable "
                             "(default: 0, then 50)")
    parser.add_argument("--legs", type=int, choices=(1, 2), default=1,
                        help="samples per period (default 1)")
    parser.add_argument("--work-ms", type=float, default=0.0,
                        help="CPU the answer spends per sample, ms (default 0)")
    parser.add_argument("--cpu-pinning", choices=("auto", "off"), default="auto",
                        help="sim on CPU 0, answer on CPU 1 (auto, with two CPUs or more)")
    parser.add_argument("--cpu-latency", choices=("auto", "hold", "off"), default="auto",
                        help="as bringup's: hold /dev/cpu_dma_latency at 0 during the runs, if "
                             "permitted, and keep the CPUs from halting in the SCHED_FIFO runs "
                             "where the kernel cannot (auto); the request only (hold); nothing "
                             "(off)")
    options = parser.parse_args()
    for name, value in (("--duration", options.duration), ("--rate", options.rate)):
        if not value > 0.0:
            parser.error(f"{name} must be > 0, got {value:g}")
    if options.work_ms < 0.0:
        parser.error(f"--work-ms must be >= 0, got {options.work_ms:g}")
    priorities = options.rt_priority or [0, 50]
    for priority in priorities:
        if not 0 <= priority <= 99:
            parser.error(f"--rt-priority must be 0..99, got {priority}")
    pinning = options.cpu_pinning == "auto" and (os.cpu_count() or 1) >= 2
    signal.signal(signal.SIGINT, signal.default_int_handler)
    print(f"# bench_floor: {machine()}, {time.strftime('%Y-%m-%d %H:%M %Z')}")
    print(f"# {options.duration:g} s per run at {options.rate:g} Hz, {options.legs} leg(s), "
          f"answer work {options.work_ms:g} ms, "
          f"{'sim on CPU 0, answer on CPU 1' if pinning else 'unpinned'}")
    fd = None
    if options.cpu_latency != "off":
        fd, held = hold_cpu_wake_latency(0)
        print(f"# {held}")
    # As bringup: with the request held, SCHED_FIFO runs keep idle CPUs from halting.
    poll_idle = fd is not None and options.cpu_latency == "auto"
    idle_notes = []
    try:
        print("\n| scheduler | load before | leg | missed (%) | latency p50 / p99 / max (ms) | "
              "sleep ended late p50 / p99 / max (ms) | sleeps > 1 ms late (periods) | "
              "steal (%) |")
        print("|---|---|---|---|---|---|---|---|")
        for priority in priorities:
            load = os.getloadavg()[0]
            per_leg, r = run(options.duration, 1.0 / options.rate, options.legs, priority,
                             options.work_ms * 1e-3, pinning, poll_idle=poll_idle)
            idle_notes.append(f"# {r['policy']}: {r['idle_cpus']}")
            if r["child_status"]:
                print(f"answering process ended with status {int(r['child_status'])}",
                      file=sys.stderr)
            for leg, t in enumerate(per_leg):
                print(f"| {r['policy']} | {load:.2f} | {leg} | {t['missed_pct']:.3f} | "
                      f"{t['latency_ms_p50']:.3f} / {t['latency_ms_p99']:.3f} / "
                      f"{t['latency_ms_max']:.2f} | {r['wake_late_ms_p50']:.3f} / "
                      f"{r['wake_late_ms_p99']:.3f} / {r['wake_late_ms_max']:.2f} | "
                      f"{int(r['stalls'])} ({int(r['stalled_periods'])}) | "
                      f"{r['steal_pct']:.2f} |", flush=True)
        print("\n" + "\n".join(idle_notes))
    except KeyboardInterrupt:
        return 130
    finally:
        if fd is not None:
            os.close(fd)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
