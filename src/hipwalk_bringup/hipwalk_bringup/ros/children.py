"""Child processes of bringup: start, watch, stop (no ROS in here).

Each child runs in a process group of its own, so that a terminal's Ctrl-C
reaches bringup only, and bringup stops the children in order: SIGTERM, a
bounded wait, then SIGKILL of the child's process group. The nodes and the
recorder take SIGTERM as they take Ctrl-C (the recorder closes its bag); a
child still importing its modules, before it has a handler, ends at once and
quietly, where SIGINT would end it with a ``KeyboardInterrupt`` traceback. The
children stay in bringup's session: Linux's scheduler (with
``sched_autogroup``, the default of most distributions) shares the CPU
between sessions first, and between the threads of one session only within
its share, so a child in a session of its own would compete with bringup as
an equal, whatever the scheduling class of bringup's monitor
(:meth:`hipwalk_bringup.ros.monitor.Monitor.yield_cpu`).

No child outlives bringup, even one killed with SIGKILL: every child is
started with the parent-death signal set (``prctl(PR_SET_PDEATHSIG,
SIGTERM)``, before its exec), so the kernel sends it SIGTERM the moment its
parent dies, and it stops as on Ctrl-C: the driver clears the valves'
enable bits as it stops (else the Arduino's watchdog, or the sim's, puts
them in their safe state), the recorder closes its bag. The kernel sends that
signal when the *thread* that forked the child ends, not its process, so
every child is forked by one thread that never ends (:func:`start_process`):
bringup starts its children from a watcher thread that ends before the run
does. A parent dying thread by thread sends it again as each of its threads
ends; a node's stop flag counts the first
(:class:`hipwalk_control.ros.spin.StopSignals`).
"""
from __future__ import annotations

import concurrent.futures
import ctypes
import os
import queue
import signal
import subprocess
import threading
from dataclasses import dataclass, field
from typing import Callable

#: What a child gets when its parent dies, and what bringup stops it with: its Ctrl-C path.
STOP_SIGNAL = signal.SIGTERM

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _libc_prctl():
    """libc's ``prctl``, looked up once, before any fork (None where there is none)."""
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                      ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    return prctl


_PRCTL = _libc_prctl()


def _die_with(parent_pid: int, signum: int) -> Callable[[], None]:
    """The ``preexec_fn`` that makes the child get ``signum`` when ``parent_pid`` dies.

    It runs in the child between fork and exec, where only the forking
    thread exists: two system calls through a function looked up before the
    fork, no lock taken, nothing imported (what makes ``preexec_fn`` unsafe
    in a process with threads).
    """
    def preexec() -> None:
        if _PRCTL is None:
            return
        if _PRCTL(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
        if os.getppid() != parent_pid:
            # The parent died before the prctl: nobody will signal. Not os.kill: until
            # the exec the parent's Python handlers are installed here and would catch it.
            os._exit(128 + signum)

    return preexec


class _Launcher:
    """The one thread that forks every child: it lives as long as the process."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def call(self, function: Callable[[], subprocess.Popen]) -> subprocess.Popen:
        """``function()`` run on the launcher thread; its result or its exception."""
        with self._lock:
            if self._thread is None:
                # Created by the first caller, it inherits that thread's scheduling
                # policy (bringup's SCHED_FIFO N - 1), and so do the children it forks.
                self._thread = threading.Thread(target=self._serve, name="child-launcher",
                                                daemon=True)
                self._thread.start()
        result: concurrent.futures.Future = concurrent.futures.Future()
        self._jobs.put((function, result))
        return result.result()

    def _serve(self) -> None:
        while True:  # never returns: the end of this thread would signal every child
            function, result = self._jobs.get()
            try:
                result.set_result(function())
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                result.set_exception(exc)


_LAUNCHER = _Launcher()


def start_process(command: list[str], **popen_kwargs) -> subprocess.Popen:
    """``subprocess.Popen(command, **popen_kwargs)``, a process that dies with this one.

    It gets :data:`STOP_SIGNAL` when this process ends, however it ends
    (SIGKILL included); it is forked by a thread that lives as long as this
    process, whichever thread calls.
    """
    preexec = _die_with(os.getpid(), STOP_SIGNAL)
    return _LAUNCHER.call(lambda: subprocess.Popen(command, preexec_fn=preexec, **popen_kwargs))


@dataclass
class Child:
    """One started node process."""

    name: str
    command: list[str]
    process: subprocess.Popen | None = None

    def start(self, env: dict[str, str] | None = None) -> None:
        self.process = start_process(self.command, stdin=subprocess.DEVNULL, env=env,
                                     process_group=0)

    def poll(self) -> int | None:
        return None if self.process is None else self.process.poll()


@dataclass
class ChildGroup:
    """The children of one bringup, stopped together."""

    children: list[Child] = field(default_factory=list)

    def add(self, name: str, command: list[str]) -> Child:
        child = Child(name, command)
        self.children.append(child)
        return child

    def start_all(self, env: dict[str, str] | None = None) -> None:
        for child in self.children:
            child.start(env)

    def first_exited(self) -> Child | None:
        """The first child that has exited, if any."""
        for child in self.children:
            if child.poll() is not None:
                return child
        return None

    def stop_all(self, timeout_s: float = 5.0) -> None:
        """SIGTERM to every running child, wait up to ``timeout_s`` in all, then SIGKILL."""
        running = [c for c in self.children if c.process is not None and c.poll() is None]
        for child in running:
            try:
                os.killpg(child.process.pid, STOP_SIGNAL)
            except ProcessLookupError:
                pass
        for child in running:
            try:
                child.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(child.process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                child.process.wait(timeout=5.0)
