"""The kernel's scheduler trace of one graph run, and the cause of each of its missed deadlines.

:class:`KernelTrace` records, in a tracefs instance of its own (the global
trace is left alone), the scheduler's ``sched_switch`` and ``sched_wakeup``
events, the page faults (``exceptions/page_fault_*`` where the kernel has
them) and the lines the graph's processes write into the instance's
``trace_marker`` (their garbage collections,
:func:`hipwalk_control.ros.realtime.trace_collections`), all on the
``mono`` clock, which is the clock of Python's ``time.monotonic`` that the
sim stamps its samples with. :func:`parse` turns the text into per-CPU run
intervals, per-thread waits for a CPU, faults and collections;
:func:`classify` gives each missed deadline one cause (see
``bench/bench_own_misses.py`` for how to read the table).
"""
from __future__ import annotations

import bisect
import collections
import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

TRACEFS = Path("/sys/kernel/tracing")
#: The events recorded (those the kernel lacks are left out).
EVENTS = ("sched/sched_switch", "sched/sched_wakeup", "exceptions/page_fault_user",
          "exceptions/page_fault_kernel")
#: A thread of the graph that waited this long for a CPU in a late window (s, summed)
#: was held off by whoever ran there.
WAIT_MIN_S = 0.2e-3
#: A garbage collection that overlaps a late window this long (s) is its cause.
GC_MIN_S = 0.1e-3
#: The next sample followed a late one within this share of a period: the sim caught
#: up after its own sleep ended late (the floor's cause).
CATCH_UP_SHARE = 0.5
#: Programs on the loop's path (a sample's way out and its answer's way back): only their
#: threads' waits for a CPU can make a deadline late (bringup's monitor and the recorder
#: only listen, below the loop's priority by design).
PATH_PROGRAMS = ("sim_node", "driver_node", "controllers_node", "trajectory_node", "force_node")
#: Thread names of Fast DDS's own threads (receive, event, flow control, discovery).
DDS_THREAD = re.compile(r"^(dds\.|recv|tev|dq\.|gc$|xmit|lease)")

_LINE = re.compile(r"^\s*(?P<comm>.*?)-(?P<tid>\d+)\s+(?:\(\s*(?P<tgid>[-\d]+)\)\s+)?\[(?P<cpu>\d+)\]"
                   r"\s+(?:\S+\s+)?(?P<ts>\d+\.\d+):\s+(?P<event>\w+):\s?(?P<body>.*)$")
_SWITCH = re.compile(r"prev_comm=(?P<pc>.*) prev_pid=(?P<pp>\d+) prev_prio=\d+ "
                     r"prev_state=(?P<ps>\S+) ==> next_comm=(?P<nc>.*) next_pid=(?P<np>\d+)")
_WAKEUP = re.compile(r"comm=(?P<c>.*) pid=(?P<p>\d+) prio=\d+ target_cpu=(?P<cpu>\d+)")
_GC = re.compile(r"hipwalk gc (?P<phase>start|stop) (?P<gen>-?\d+)")


class TraceUnavailable(RuntimeError):
    """The kernel trace cannot be used here (the one-line reason is the message)."""


class KernelTrace:
    """A tracefs instance recording the scheduler's events on the ``mono`` clock."""

    def __init__(self, name: str, buffer_kb: int) -> None:
        self.root = TRACEFS
        self.path = TRACEFS / "instances" / name
        self.buffer_kb = buffer_kb

    @property
    def marker(self) -> Path:
        """The instance's ``trace_marker``: lines written there stand in the trace."""
        return self.path / "trace_marker"

    def _write(self, name: str, value: str) -> None:
        (self.path / name).write_text(value)

    def open(self) -> list[str]:
        """Mount tracefs if needed, make the instance, choose the clock and events.

        Returns the events recorded. Raises :class:`TraceUnavailable`.
        """
        if not (self.root / "instances").is_dir():
            subprocess.run(["mount", "-t", "tracefs", "nodev", str(self.root)],
                           capture_output=True, check=False)
        if not (self.root / "instances").is_dir():
            raise TraceUnavailable(f"no tracefs at {self.root} (and it could not be mounted; "
                                   f"run as root)")
        try:
            self.path.mkdir()
        except OSError as exc:
            raise TraceUnavailable(f"cannot make the trace instance {self.path}: "
                                   f"{exc.strerror or exc}") from exc
        try:
            self._write("tracing_on", "0")
            self._write("trace_clock", "mono")
            self._write("buffer_size_kb", str(self.buffer_kb))
            self._write("options/record-tgid", "1")
            enabled = []
            for event in EVENTS:
                switch = self.path / "events" / event / "enable"
                if switch.exists():
                    switch.write_text("1")
                    enabled.append(event.split("/")[1])
        except OSError as exc:
            self.close()
            raise TraceUnavailable(f"cannot set up the trace instance {self.path}: "
                                   f"{exc.strerror or exc}") from exc
        if "sched_switch" not in enabled:
            self.close()
            raise TraceUnavailable("the kernel has no sched_switch event")
        return enabled

    def start(self) -> None:
        """Empty the buffer and record."""
        self._write("trace", "")
        self._write("tracing_on", "1")

    def stop(self) -> None:
        self._write("tracing_on", "0")

    def lost(self) -> int:
        """Events the buffer had no room for (its ``overrun`` counts, over the CPUs)."""
        total = 0
        for stats in (self.path / "per_cpu").glob("cpu*/stats"):
            for line in stats.read_text().splitlines():
                if line.startswith("overrun:"):
                    total += int(line.split()[1])
        return total

    def save(self, target: Path) -> None:
        """Copy the recorded text to ``target``."""
        with open(self.path / "trace", "rb") as source, open(target, "wb") as sink:
            while chunk := source.read(1 << 20):
                sink.write(chunk)

    def close(self) -> None:
        """Remove the instance (its buffer is freed)."""
        try:
            self._write("tracing_on", "0")
        except OSError:
            pass
        try:
            self.path.rmdir()
        except OSError:
            pass


@dataclass
class Trace:
    """What :func:`parse` read: per CPU the run intervals, per thread waits, faults and collections."""

    #: cpu -> (starts, ends, tids), each sorted by start: who ran there from when to when.
    runs: dict[int, tuple[list[float], list[float], list[int]]] = field(default_factory=dict)
    #: tid -> [(runnable since, ran at, cpu)]: the thread waited for that CPU.
    waits: dict[int, list[tuple[float, float, int]]] = field(default_factory=dict)
    #: tid -> sorted fault times.
    faults: dict[int, list[float]] = field(default_factory=dict)
    #: tid -> [(start, stop, generation)] of its process's garbage collections.
    collections: dict[int, list[tuple[float, float, int]]] = field(default_factory=dict)
    comm: dict[int, str] = field(default_factory=dict)
    tgid: dict[int, int] = field(default_factory=dict)
    first_s: float = float("inf")
    last_s: float = float("-inf")
    events: int = 0


def parse(path: Path) -> Trace:
    """Read a saved trace (the instance's ``trace`` text)."""
    trace = Trace()
    running: dict[int, tuple[float, int]] = {}  # cpu -> (since, tid)
    runnable: dict[int, tuple[float, int]] = {}  # tid -> (since, cpu)
    gc_open: dict[int, tuple[float, int]] = {}
    runs: dict[int, list[tuple[float, float, int]]] = collections.defaultdict(list)
    with open(path, encoding="utf-8", errors="replace") as stream:
        for line in stream:
            if line.startswith("#"):
                continue
            m = _LINE.match(line)
            if m is None:
                continue
            ts = float(m["ts"])
            tid = int(m["tid"])
            cpu = int(m["cpu"])
            event = m["event"]
            trace.events += 1
            trace.first_s = min(trace.first_s, ts)
            trace.last_s = max(trace.last_s, ts)
            if m["tgid"] and m["tgid"].lstrip("-").isdigit() and int(m["tgid"]) > 0:
                trace.tgid[tid] = int(m["tgid"])
            if tid:
                trace.comm.setdefault(tid, m["comm"])
            if event == "sched_switch":
                s = _SWITCH.match(m["body"])
                if s is None:
                    continue
                prev, nxt = int(s["pp"]), int(s["np"])
                since, _ = running.get(cpu, (ts, prev))
                runs[cpu].append((since, ts, prev))
                running[cpu] = (ts, nxt)
                trace.comm[nxt] = s["nc"]
                if prev and s["ps"].startswith("R"):  # preempted: it waits for a CPU
                    runnable[prev] = (ts, cpu)
                else:
                    runnable.pop(prev, None)  # woken while still running: it did not wait
                if nxt in runnable:
                    waited_since, _ = runnable.pop(nxt)
                    trace.waits.setdefault(nxt, []).append((waited_since, ts, cpu))
            elif event == "sched_wakeup":
                w = _WAKEUP.match(m["body"])
                if w is not None:
                    woken = int(w["p"])
                    trace.comm.setdefault(woken, w["c"])
                    runnable.setdefault(woken, (ts, int(w["cpu"])))
            elif event.startswith("page_fault"):
                trace.faults.setdefault(tid, []).append(ts)
            elif event == "tracing_mark_write":
                g = _GC.search(m["body"])
                if g is None:
                    continue
                if g["phase"] == "start":
                    gc_open[tid] = (ts, int(g["gen"]))
                elif tid in gc_open:
                    start, generation = gc_open.pop(tid)
                    trace.collections.setdefault(tid, []).append((start, ts, generation))
    for cpu, (since, tid) in running.items():
        runs[cpu].append((since, trace.last_s, tid))
    for cpu, items in runs.items():
        items.sort()
        trace.runs[cpu] = ([a for a, _, _ in items], [b for _, b, _ in items],
                           [t for _, _, t in items])
    for times in trace.faults.values():
        times.sort()
    return trace


def holders(trace: Trace, cpu: int, start_s: float, end_s: float) -> dict[int, float]:
    """tid -> seconds it ran on ``cpu`` between ``start_s`` and ``end_s`` (0: idle)."""
    out: dict[int, float] = collections.defaultdict(float)
    starts, ends, tids = trace.runs.get(cpu, ([], [], []))
    i = max(0, bisect.bisect_right(starts, start_s) - 1)
    while i < len(starts) and starts[i] < end_s:
        overlap = min(ends[i], end_s) - max(starts[i], start_s)
        if overlap > 0.0:
            out[tids[i]] += overlap
        i += 1
    return out


@dataclass
class Graph:
    """Who is who in a trace: the graph's processes and the sim's loop thread."""

    processes: dict[int, str]  # pid -> name (bench_realtime's CpuWatch names)
    loop_tid: int = 0  # the sim's realtime loop

    def process_of(self, trace: Trace, tid: int) -> str | None:
        """The graph process name of thread ``tid``, None outside the graph."""
        return self.processes.get(trace.tgid.get(tid, tid))

    def on_path(self, trace: Trace, tid: int) -> bool:
        """Whether ``tid`` is a thread of a process on the loop's path (:data:`PATH_PROGRAMS`)."""
        process = self.process_of(trace, tid)
        return process is not None and process.rsplit("/", 1)[-1] in PATH_PROGRAMS

    def label(self, trace: Trace, tid: int) -> str:
        """A thread's name for the table: its process, and which thread of it."""
        if tid == 0:
            return "idle"
        comm = trace.comm.get(tid, "?")
        process = self.process_of(trace, tid)
        if process is None:  # without its number: kworker/1:2 -> kworker
            return re.sub(r"[/:.-]?\d+(:\d+)?$", "", comm) or comm
        if tid == self.loop_tid:
            return f"{process} loop"
        if trace.tgid.get(tid, tid) == tid:
            return f"{process} main"
        if DDS_THREAD.match(comm):
            return f"{process} {re.sub(r'[.]?[0-9]+$', '', comm)}"
        return f"{process} other thread"  # Python's and rclpy's own, named as the process

    def holder(self, trace: Trace, tid: int, waiter: int) -> tuple[str, str]:
        """(cause, detail) of thread ``tid`` holding the CPU thread ``waiter`` of the path waited for."""
        ahead = f"{self.label(trace, tid)} ahead of {self.label(trace, waiter)}"
        if tid == 0:
            return ("host: a thread waited on an idle CPU (vCPU not run)",
                    f"for {self.label(trace, waiter)}")
        if self.process_of(trace, tid) is None:
            return ("outside the graph held the CPU", ahead)
        if DDS_THREAD.match(trace.comm.get(tid, "")):
            return ("a DDS thread held the CPU", ahead)
        return ("a hipwalk thread held the CPU", ahead)


def classify(trace: Trace, graph: Graph, published_s: float, next_s: float | None,
             answered_s: float, period_s: float) -> tuple[str, str]:
    """(cause, detail) of one missed deadline.

    Parameters
    ----------
    trace, graph : Trace, Graph
        The run's trace and who is who in it.
    published_s, next_s, answered_s : float
        When the late sample was published, the next one was (None: unknown), and
        the answer arrived; s, monotonic.
    period_s : float
        The control period, s.

    Returns
    -------
    (cause, detail) : tuple of str
        The first of these that holds: a garbage collection in a process on the path
        overlapped the window by :data:`GC_MIN_S`; threads on the loop's
        path waited :data:`WAIT_MIN_S` or more for a CPU (the cause is who held
        it the longest meanwhile); a thread on the path took a page fault; the sim
        caught up after its own sleep ended late; none of these (unattributed).
    """
    catch_up = next_s is not None and next_s - published_s < CATCH_UP_SHARE * period_s
    # After a late wake the window starts a period earlier: it holds the sleep's end.
    start_s = published_s - period_s if catch_up else published_s
    end_s = answered_s
    if start_s < trace.first_s or end_s > trace.last_s:
        return ("not in the trace", "")
    for tid, spans in trace.collections.items():
        process = graph.process_of(trace, tid)
        overlap = sum(max(0.0, min(b, end_s) - max(a, start_s)) for a, b, _ in spans)
        if graph.on_path(trace, tid) and overlap >= GC_MIN_S:
            generation = max(g for a, b, g in spans if b > start_s and a < end_s)
            return ("Python GC", f"{process} generation {generation}")
    waited_s = 0.0
    held: dict[tuple[str, str], float] = collections.defaultdict(float)
    for tid, spans in trace.waits.items():
        if not graph.on_path(trace, tid):
            continue
        for a, b, cpu in spans:
            a, b = max(a, start_s), min(b, end_s)
            if b <= a:
                continue
            waited_s += b - a
            for holder, seconds in holders(trace, cpu, a, b).items():
                if holder != tid:
                    held[graph.holder(trace, holder, tid)] += seconds
    if waited_s >= WAIT_MIN_S and held:
        return max(held.items(), key=lambda item: item[1])[0]
    for tid, times in trace.faults.items():
        if not graph.on_path(trace, tid):
            continue
        i = bisect.bisect_left(times, start_s)
        if i < len(times) and times[i] <= end_s:
            return ("a page fault", graph.label(trace, tid))
    if catch_up:
        return ("the sim's own sleep ended late (the floor's cause)", "")
    return ("unattributed: nothing waited (the loop's own work, or host steal)", "")
