"""How a process of the loop runs: SCHED_FIFO priority, CPU affinity, CPU wake-up latency, a frozen heap.

When :data:`GC_TRACE_ENV` names a kernel trace marker (``bench/bench_own_misses.py
--trace`` sets it), :func:`trace_collections` writes every garbage collection's
start and end into that trace.

Operating-system calls only (no ROS): bringup applies them to itself, and
:func:`hipwalk_control.ros.spin.run_node` to a node's process as its runtime
parameters say (:mod:`hipwalk_control.ros.runtime`).
"""
from __future__ import annotations

import gc
import os
import signal
import sys
from typing import Callable, Sequence

#: Environment variable naming a tracefs ``trace_marker`` file: when set, each process of
#: the graph writes its garbage collections there (:func:`trace_collections`).
GC_TRACE_ENV = "HIPWALK_GC_TRACE_MARKER"


def _threads() -> set[int]:
    """The thread ids of this process (Linux: ``/proc/self/task``)."""
    return {int(name) for name in os.listdir("/proc/self/task")}


def _for_every_thread(apply: Callable[[int], None]) -> None:
    """``apply(tid)`` for every thread of this process, also those started meanwhile.

    Raises what ``apply`` raises for the first thread it fails on, except for
    a thread that ended meanwhile.
    """
    done: set[int] = set()
    while True:
        todo = _threads() - done
        if not todo:
            return
        for tid in sorted(todo):
            try:
                apply(tid)
            except ProcessLookupError:
                pass  # ended meanwhile
        done |= todo


def set_realtime_priority(priority: int, every_thread: bool = False) -> str:
    """Run this thread (or every thread of the process), and every thread it starts from now on,
    under SCHED_FIFO ``priority``.

    On a 2-core machine with other work, the normal scheduler lets a busy
    process delay a 1 kHz loop by milliseconds; SCHED_FIFO runs the loop as
    soon as it is woken (docs/BENCHMARKS.md). The kernel's real-time
    throttling (``sched_rt_runtime_us``) still leaves the rest of the machine
    5 %. bringup calls it for itself before ``rclpy.init``, so that its DDS
    threads and its children inherit it; a node's process calls it with
    ``every_thread`` once its nodes exist (their parameters say the
    priority), so that the DDS threads started with the first node run under
    it too.

    Parameters
    ----------
    priority : int
        1..99 (0: leave the scheduler alone).
    every_thread : bool
        Every thread of this process, not only the calling one.

    Returns
    -------
    str
        What was done, for the log: the policy set, or why it could not be
        (no CAP_SYS_NICE and no ``rtprio`` limit: the process runs on normally).
    """
    if priority == 0:
        return "normal scheduler"
    param = os.sched_param(priority)
    try:
        if every_thread:
            _for_every_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, param))
        else:
            os.sched_setscheduler(0, os.SCHED_FIFO, param)
    except PermissionError:
        return (f"SCHED_FIFO priority {priority} not permitted (needs CAP_SYS_NICE or an "
                f"rtprio limit, e.g. '@realtime - rtprio 99' in /etc/security/limits.conf): "
                f"running under the normal scheduler")
    return f"SCHED_FIFO priority {priority}"


def set_cpu_affinity(cpus: set[int], every_thread: bool = False) -> str:
    """Run this thread (or every thread of the process), and every thread it starts from now on,
    on ``cpus`` only.

    Two busy 1 kHz processes on two cores answer sooner each on a core of
    its own than when the scheduler moves them (docs/BENCHMARKS.md). A node's
    process calls it with ``every_thread`` once its nodes exist, as
    :func:`set_realtime_priority`.

    Parameters
    ----------
    cpus : set of int
        CPU numbers.
    every_thread : bool
        Every thread of this process, not only the calling one.

    Returns
    -------
    str
        What was done, for the log (or why not: a CPU this process may not use).
    """
    try:
        if every_thread:
            _for_every_thread(lambda tid: os.sched_setaffinity(tid, cpus))
        else:
            os.sched_setaffinity(0, cpus)
    except OSError as exc:
        return f"CPU affinity {sorted(cpus)} not possible ({exc}): running on every CPU"
    return f"pinned to CPU {','.join(str(cpu) for cpu in sorted(cpus))}"


#: The kernel's PM QoS device for CPU wake-up latency (Linux).
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def hold_cpu_wake_latency(latency_us: int = 0, device: str = CPU_LATENCY_DEVICE
                          ) -> tuple[int | None, str]:
    """Keep every CPU's wake-up latency at most ``latency_us`` while the returned fd is open.

    The kernel's PM QoS request (what ``cyclictest`` does by default): no CPU
    enters an idle state that takes longer than ``latency_us`` to leave. At 0
    an idle CPU polls instead of halting. Measured on this project's 2-core
    VM (the ``haltpoll`` idle driver): code ran about ten times slower after
    a vCPU had halted, and the loop spent about 40 % of its CPU time per
    period on that. Held at 0, one leg's CPU per period went from 0.40-0.48
    to 0.24-0.31 ms per process and its latency p99 from 1.09-1.57 to
    0.57-0.77 ms (CHANGELOG.md). The price: idle CPUs spin, so the host sees
    them busy. The request ends when the fd is closed, also when the process
    is killed.

    Parameters
    ----------
    latency_us : int
        The longest wake-up latency to allow, microseconds (>= 0).
    device : str
        The PM QoS device (a test can pass a plain file).

    Returns
    -------
    (int or None, str)
        The fd to keep open (None if nothing is held) and what was done, for
        the log (or why not: no device, or no write access to it, which
        needs root or a udev rule).
    """
    if latency_us < 0:
        raise ValueError(f"latency_us must be >= 0, got {latency_us}")
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as exc:
        return None, (f"CPU wake-up latency left to the system (cannot open {device}: "
                      f"{exc.strerror or exc})")
    try:
        os.write(fd, latency_us.to_bytes(4, sys.byteorder, signed=True))  # an s32, native order
    except OSError as exc:
        os.close(fd)
        return None, f"CPU wake-up latency left to the system ({device}: {exc.strerror or exc})"
    return fd, f"CPU wake-up latency held at {latency_us} us ({device}) while the run lasts"


#: What drives the CPUs' idle states (Linux sysfs); ``none``, or no file: no cpuidle driver.
CPUIDLE_DRIVER_FILE = "/sys/devices/system/cpu/cpuidle/current_driver"

#: A poller: a shell loop that spins while the process that started it (``$1``) exists.
#: It asks once every 500 turns of its loop, so that it spins in user space (a turn with
#: the question took ~10x a turn without); a shell starts in about a millisecond of CPU,
#: which matters under SCHED_IDLE.
_POLLER_PROGRAM = ('while kill -0 "$1" 2>/dev/null; do '
                   'i=0; while [ "$i" -lt 500 ]; do i=$((i + 1)); done; done')
#: The name a poller shows in ``ps`` (its ``$0``).
POLLER_NAME = "hipwalk-cpu-poller"
#: A poller's standard streams: not the caller's, whose readers would wait for the poller's end.
_TO_DEV_NULL = [(os.POSIX_SPAWN_OPEN, fd, os.devnull, os.O_RDWR, 0) for fd in (0, 1, 2)]


def cpuidle_driver(driver_file: str = CPUIDLE_DRIVER_FILE) -> str | None:
    """The kernel's cpuidle driver (``haltpoll``, ``intel_idle``, ...), or None if it has none."""
    try:
        with open(driver_file, encoding="ascii") as stream:
            name = stream.read().strip()
    except OSError:
        return None
    return None if name in ("", "none") else name


def poll_idle_cpus(cpus: Sequence[int], driver_file: str = CPUIDLE_DRIVER_FILE
                   ) -> tuple[list[int], str]:
    """Keep ``cpus`` from halting while idle when no cpuidle driver can: one spinning process each.

    :func:`hold_cpu_wake_latency` keeps CPUs out of deep idle states through
    the kernel's cpuidle driver. A kernel without one (``current_driver``
    reads ``none``, as on a firecracker VM) idles every CPU with a plain halt,
    whatever the request says; on such a VM a halted vCPU gives its core
    back to the host and is woken late. There one process per CPU, pinned
    to it under SCHED_IDLE, spins instead, so the CPU never idles: a
    SCHED_FIFO thread of the loop preempts it as soon as it is woken.
    Measured on a 2-core VM without a cpuidle driver (graph against floor,
    docs/BENCHMARKS.md): own missed deadlines +0.99 percentage points
    without the pollers, +0.69 to +0.80 with them (one leg); +1.9 / +2.5
    without, +1.3 to +1.8 with them (two legs). Call it
    only for a loop under SCHED_FIFO: under the normal scheduler SCHED_IDLE
    is a low weight, not a lower class, and the spinner would share the CPU
    with the loop. A poller ends by itself once the calling process has
    gone (also after SIGKILL), within a time slice of its own even on busy
    CPUs; :func:`stop_polling` ends it at once.

    Parameters
    ----------
    cpus : sequence of int
        The CPUs to keep busy.
    driver_file : str
        The sysfs file naming the cpuidle driver (a test can pass a plain file).

    Returns
    -------
    (list of int, str)
        The pollers' process ids (empty if none is needed or none could start)
        and what was done, for the log.
    """
    driver = cpuidle_driver(driver_file)
    if driver is not None:
        return [], f"idle CPUs left to the {driver} cpuidle driver"
    pids: list[int] = []
    try:
        for cpu in cpus:
            # posix_spawn takes no SCHED_IDLE: the normal policy (never the caller's
            # SCHED_FIFO, not for an instant), then SCHED_IDLE and the CPU from here.
            pid = os.posix_spawn("/bin/sh", ["sh", "-c", _POLLER_PROGRAM, POLLER_NAME,
                                             str(os.getpid())], os.environ,
                                 file_actions=_TO_DEV_NULL,
                                 scheduler=(os.SCHED_OTHER, os.sched_param(0)))
            pids.append(pid)
            os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))
            os.sched_setaffinity(pid, {cpu})
    except OSError as exc:
        stop_polling(pids)
        return [], f"idle CPUs left to halt (no cpuidle driver; a poller could not start: {exc})"
    return pids, (f"no cpuidle driver: CPU {','.join(str(cpu) for cpu in cpus)} kept from "
                  f"halting by a SCHED_IDLE poller each while the run lasts")


def stop_polling(pids: Sequence[int]) -> None:
    """End the pollers :func:`poll_idle_cpus` started, and reap them."""
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    for pid in pids:
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:
            pass  # already reaped


def freeze_start_up_heap() -> None:
    """Keep what exists now out of every later garbage collection (``gc.freeze``).

    Call once the nodes are built and their kernels compiled. numba, rclpy
    and the compiled kernels leave about a million objects behind; Python's
    full (generation 2) collection walks all of them and was measured to
    stop a node for 50-250 ms, now and then, in the middle of a 1 kHz run
    (docs/BENCHMARKS.md). Frozen, a collection only walks what the run
    itself allocates; reference cycles made later are still collected.
    """
    gc.collect()
    gc.freeze()


def trace_collections(environ: dict[str, str] | None = None) -> bool:
    """Write each garbage collection's start and stop into the trace marker :data:`GC_TRACE_ENV` names.

    Only when that variable is set (a bench that traces the kernel's scheduler
    sets it): the lines ``hipwalk gc start <generation>`` and ``hipwalk gc stop
    <generation>`` then stand in the kernel trace beside the scheduler's
    events, on the same clock, so a late sample can be laid beside the
    collection that stopped a node. Returns whether the hook is installed
    (not when unset, or the marker cannot be opened).
    """
    path = (os.environ if environ is None else environ).get(GC_TRACE_ENV, "")
    if not path:
        return False
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        print(f"{GC_TRACE_ENV}: garbage collections not traced ({exc.strerror or exc})",
              file=sys.stderr, flush=True)
        return False

    def mark(phase: str, info: dict[str, int]) -> None:
        try:
            os.write(fd, f"hipwalk gc {phase} {info.get('generation', -1)}".encode())
        except OSError:
            pass  # the trace ended first: nothing to mark into

    gc.callbacks.append(mark)
    return True
