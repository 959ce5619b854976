"""Child processes of bringup: start, watch, stop (no ROS in here).

Each child runs in a process group of its own, so that a terminal's Ctrl-C
reaches bringup only, and bringup stops the children in order: SIGINT, a
bounded wait, then SIGKILL of the child's process group. The children stay
in bringup's session: Linux's scheduler (with ``sched_autogroup``, the
default of most distributions) shares the CPU between sessions first, and
between the threads of one session only within its share, so a child in a
session of its own would compete with bringup as an equal, whatever the
scheduling class of bringup's monitor (:meth:`hipwalk_bringup.monitor.Monitor.yield_cpu`).
"""
from __future__ import annotations

from hipwalk_control.install_paths import executable  # noqa: F401  (re-exported)

import os
import signal
import subprocess
from dataclasses import dataclass, field


@dataclass
class Child:
    """One started node process."""

    name: str
    command: list[str]
    process: subprocess.Popen | None = None
    extra_env: dict[str, str] = field(default_factory=dict)  # on top of the inherited environment

    def start(self, env: dict[str, str] | None = None) -> None:
        if self.extra_env:
            env = {**(os.environ if env is None else env), **self.extra_env}
        self.process = subprocess.Popen(self.command, stdin=subprocess.DEVNULL,
                                        env=env, process_group=0)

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
        """SIGINT to every running child, wait up to ``timeout_s`` in all, then SIGKILL."""
        running = [c for c in self.children if c.poll() is None]
        for child in running:
            try:
                os.killpg(child.process.pid, signal.SIGINT)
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
