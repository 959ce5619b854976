"""Soak bench: a long realtime run of two legs with recording; does anything grow?

    python bench/bench_soak.py                  # 10 minutes, two legs, realtime, recording
    python bench/bench_soak.py --minutes 1      # a short check of the bench itself
    python bench/bench_soak.py --keep bags/     # keep the bag (default: a temporary folder)
    python bench/bench_soak.py --rt-priority 0  # the loop under the normal scheduler
    python bench/bench_soak.py --controllers combined   # a controller process per leg

Runs ``bringup --legs 2 --timing realtime --record`` for the duration and prints

* memory per process: RSS and its anonymous part (``/proc/<pid>/status``
  VmRSS, RssAnon) sampled every
  ``--sample`` seconds: after the warm-up, at the end and the
  slope of a straight-line fit (MiB/min);
* message loss: the recorder's DDS reception counts per topic (publication
  numbers: messages lost in transport), from the bag's metadata;
* tracking drift: RMS theta1 error per leg for each minute of the run, from
  every ``hip/torque`` this process heard (and how many it heard).

Nothing is asserted (a benchmark prints figures; tests/ holds the checks).
Run with the workspace sourced (``source scripts/env.sh``). On a shared
machine realtime figures depend on the load of the moment.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from graph_processes import TAG_ENV, bag_reception, tagged
from hipwalk_bringup.ros.bringup import CONTROLLER_LAYOUTS

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BRINGUP = ROOT / "install" / "hipwalk_bringup" / "lib" / "hipwalk_bringup" / "bringup"
LEGS = ("left", "right")


def rss_mib(pid: int) -> tuple[float, float] | None:
    """(VmRSS, RssAnon) of ``pid`` in MiB; None once it is gone.

    VmRSS also counts the pages of shared libraries and of Fast DDS's shared
    memory segments as they are first touched (bounded); RssAnon is the
    process's own heap and stacks, where a leak shows.
    """
    try:
        fields = dict(line.split(":", 1) for line in
                      Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
        return (int(fields["VmRSS"].split()[0]) / 1024.0,
                int(fields["RssAnon"].split()[0]) / 1024.0)
    except (OSError, KeyError, ValueError):
        return None


class TorqueProbe:
    """Every hip/torque of both legs: squared theta1 error per minute of samples."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from hipwalk_control.ros import topics
        from hipwalk_msgs.msg import HipTorque

        rclpy.init()
        self.node = rclpy.create_node("soak_probe")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.first: dict[str, int] = {}
        self.sums: dict[str, dict[int, list[float]]] = {leg: {} for leg in LEGS}
        for leg in LEGS:
            self.node.create_subscription(HipTorque, f"/{leg}/hip/torque",
                                          lambda msg, leg=leg: self._on(leg, msg), topics.STATE_QOS)

    def _on(self, leg: str, msg) -> None:
        first = self.first.setdefault(leg, msg.sequence)
        minute = (msg.sequence - first) // 60000
        entry = self.sums[leg].setdefault(minute, [0.0, 0])
        entry[0] += msg.theta1_error_rad ** 2
        entry[1] += 1

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="run length (default 10)")
    parser.add_argument("--sample", type=float, default=10.0, help="RSS sample period, s")
    parser.add_argument("--warmup", type=float, default=30.0,
                        help="RSS growth is counted from this many seconds into the run")
    parser.add_argument("--keep", help="record the bag here and keep it (default: temporary)")
    parser.add_argument("--rt-priority", type=int, metavar="N",
                        help="bringup --rt-priority N (default: bringup's, from gains.yaml)")
    parser.add_argument("--controllers", choices=CONTROLLER_LAYOUTS,
                        help="bringup --controllers (default: bringup's)")
    options = parser.parse_args(argv)
    if options.rt_priority is not None and not 0 <= options.rt_priority <= 99:
        parser.error(f"--rt-priority must be 0..99, got {options.rt_priority}")
    passed = ([] if options.rt_priority is None
              else ["--rt-priority", str(options.rt_priority)])
    passed += [] if options.controllers is None else ["--controllers", options.controllers]
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tag = uuid.uuid4().hex
    folder = Path(options.keep) if options.keep else Path(tempfile.mkdtemp(prefix="hipwalk_soak_"))
    folder.mkdir(parents=True, exist_ok=True)
    bag = folder / f"soak_{tag[:8]}"
    duration_s = options.minutes * 60.0
    probe = TorqueProbe()
    log = open(folder / f"soak_{tag[:8]}.log", "w", encoding="utf-8")
    bringup = subprocess.Popen(
        [str(BRINGUP), "--legs", "2", "--timing", "realtime", "--duration", f"{duration_s:g}",
         "--quiet", "--record", str(folder), "--bag-name", bag.name, *passed],
        stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        env={**os.environ, TAG_ENV: tag}, start_new_session=True)
    samples: dict[str, list[tuple[float, float]]] = {}
    started = time.monotonic()
    try:
        while bringup.poll() is None:
            probe.spin(options.sample)
            now = time.monotonic() - started
            for pid, name in tagged(tag).items():
                value = rss_mib(pid)
                if value is not None:
                    samples.setdefault(name, []).append((now, *value))
            heard = sum(entry[1] for bins in probe.sums.values() for entry in bins.values())
            print(f"soak: {now:6.0f} s, {heard} torque messages heard, {len(samples)} processes",
                  file=sys.stderr, flush=True)
            if now > duration_s + 600:
                print("soak: bringup did not end: interrupting it", file=sys.stderr)
                os.killpg(bringup.pid, signal.SIGINT)
                bringup.wait(timeout=120)
    except KeyboardInterrupt:
        os.killpg(bringup.pid, signal.SIGINT)
        bringup.wait(timeout=120)
    finally:
        probe.spin(1.0)
        probe.close()
        log.close()
    print(f"\n# Soak: {options.minutes:g} min, two legs, realtime, recording"
          f"{''.join(f' {arg}' for arg in passed)} "
          f"(bringup exit code {bringup.returncode}; log {log.name})\n")
    print("## Memory (MiB): VmRSS, and RssAnon (the heap, where a leak shows)\n")
    print("| process | RSS after warm-up | end | slope (MiB/min) | anon after warm-up | end | "
          "slope (MiB/min) | samples |")
    print("|---|---|---|---|---|---|---|---|")
    for name in sorted(samples):
        series = np.array(samples[name])
        late = series[series[:, 0] >= min(options.warmup, series[-1, 0])]
        cells = []
        for column in (1, 2):
            slope = (np.polyfit(late[:, 0] / 60.0, late[:, column], 1)[0] if len(late) > 2
                     else float("nan"))
            cells.append(f"{late[0, column]:.1f} | {late[-1, column]:.1f} | {slope:+.3f}")
        print(f"| {name} | {' | '.join(cells)} | {len(series)} |")
    print("\n## Message loss (recorder's DDS publication numbers)\n")
    try:
        reception = bag_reception(bag)
        print("| topic | received | lost in transport | missed before first |")
        print("|---|---|---|---|")
        for topic, r in sorted(reception.items()):
            print(f"| {topic} | {r['received']} | {r['lost_between']} | {r['missed_before_first']} |")
    except (FileNotFoundError, ValueError) as exc:
        print(f"no complete bag: {exc}")
    print("\n## Tracking drift (RMS theta1 error per minute, rad; messages heard)\n")
    minutes = sorted({m for leg in LEGS for m in probe.sums[leg]})
    print("| minute | " + " | ".join(f"{leg} RMS | {leg} heard" for leg in LEGS) + " |")
    print("|---|" + "---|---|" * len(LEGS))
    for minute in minutes:
        cells = []
        for leg in LEGS:
            total, count = probe.sums[leg].get(minute, (0.0, 0))
            cells.append(f"{np.sqrt(total / count):.4f} | {count}" if count else "n/a | 0")
        print(f"| {minute} | " + " | ".join(cells) + " |")
    print("\n## bringup's own summary\n")
    lines = Path(log.name).read_text(encoding="utf-8", errors="replace").splitlines()
    print("\n".join(line for line in lines if line.startswith(("|", "bringup:", "record:"))
                    or "latency" in line or "missed" in line))
    if not options.keep:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)
    return bringup.returncode or 0


if __name__ == "__main__":
    raise SystemExit(main())
