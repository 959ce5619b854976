"""Helpers for graph tests: real node processes on a private ROS domain.

Every test module gets its own ROS_DOMAIN_ID (conftest.py) and keeps
discovery on localhost, so one module's processes never reach the next's,
and two runs on one machine rarely share a domain. Every process a test
starts is stopped by that test (SIGINT, a bounded wait, then SIGKILL), also
when the test fails, and so is every process those started (stop_all).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Callable, Sequence

from hipwalk_control.ros import topics
from hipwalk_control.ros.install_paths import executable

ROOT = Path(__file__).resolve().parents[1]


class Recorder:
    """Collects the messages of one topic, keyed by sequence, as fast as they arrive.

    Each message the executor hands over is followed by every one waiting in
    the subscription, taken directly (as the recorder does): one ``spin_once``
    per message costs a loaded machine's test process tens of milliseconds,
    so a listener fed one at a time falls behind a 1 kHz graph (measured: 20
    messages per second with two busy loops beside a recording graph).
    """

    def __init__(self, node, msg_type, topic: str) -> None:
        self.messages: dict[int, object] = {}
        self._msg_type = msg_type
        self.subscription = node.create_subscription(
            msg_type, topic, self._on_message,
            topics.LISTENER_QOS)  # 10 s deep: a test process slowed by load loses none

    def _on_message(self, message) -> None:
        self.messages[message.sequence] = message
        handle = self.subscription.handle
        while True:
            with handle:
                item = handle.take_message(self._msg_type, False)
            if item is None:
                return
            self.messages[item[0].sequence] = item[0]


class Processes:
    """Processes started by one test; :meth:`stop_all` ends every one."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.running: list[tuple[str, subprocess.Popen]] = []
        # Every process started here, and every process those start (bringup's
        # children, in sessions of their own), inherits this mark: stop_all finds them all.
        self.mark = uuid.uuid4().hex
        self._process_marks: dict[int, str] = {}  # pid -> the mark of that one's tree

    def start(self, package: str, name: str, *args: str, label: str | None = None,
              env: dict | None = None, prefix: Sequence[str] = ()) -> subprocess.Popen:
        """Start an installed executable; ``prefix``: a command that runs it (``setpriv ...``).

        ``env``: variables to set for it (None: to leave out of its environment).
        """
        label = label or name
        # Appended: a process started again under the same label (a restarted
        # controller) keeps the log of the one before it, each run under its own header.
        log = open(self.log_dir / f"{label}.log", "a", encoding="utf-8")
        log.write(f"=== {label}: {' '.join([*prefix, name, *args])}\n")
        log.flush()
        process_mark = uuid.uuid4().hex
        process = subprocess.Popen(
            [*prefix, str(executable(package, name)), *args],
            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env={name: value for name, value in {**os.environ, **(env or {})}.items()
                 if value is not None} | {GROUP_MARK: self.mark, PROCESS_MARK: process_mark},
            start_new_session=True,  # its own process group: a signal reaches its children
        )
        self._process_marks[process.pid] = process_mark
        self.running.append((label, process))
        return process

    def tree(self, process: subprocess.Popen, named: str | None = None) -> list[int]:
        """PIDs of the live processes of ``process``'s tree: itself and what it started
        (bringup's children run in sessions of their own), also once it has exited.

        ``named``: only those whose command line contains it (a program's name).
        """
        pids = marked_processes(PROCESS_MARK, self._process_marks[process.pid])
        if named is None:
            return pids
        return [pid for pid in pids if named in _cmdline(pid)]

    def output(self, label: str) -> str:
        return (self.log_dir / f"{label}.log").read_text(encoding="utf-8", errors="replace")

    def tails(self, *labels: str, chars: int = 4000) -> str:
        """The end of each process log, for a failure message."""
        return "\n".join(f"--- {label}.log (end):\n" + self.output(label)[-chars:]
                         for label in labels)

    @staticmethod
    def stop(process: subprocess.Popen, timeout_s: float = 10.0) -> int:
        """SIGINT, wait up to ``timeout_s``, then SIGKILL the process group."""
        if process.poll() is None:
            try:
                os.killpg(process.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=5.0)
        return process.returncode

    def stop_all(self) -> None:
        """Stop every started process; then kill what they left running, and fail on it.

        A process that outlives the one that started it (a child of a bringup
        that was killed, or that did not stop it) would go on publishing on
        this module's domain into the next tests.
        """
        for _, process in reversed(self.running):
            self.stop(process)
        self.running.clear()
        left = marked_processes(GROUP_MARK, self.mark)
        if not left:
            return
        described = [f"{pid}: {_cmdline(pid)}" for pid in left]
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        wait_until(lambda: not marked_processes(GROUP_MARK, self.mark), 10.0,
                   what="the processes left running to die")
        raise AssertionError("processes left running after their test stopped its own:\n"
                             + "\n".join(described))


#: Environment variables carrying a Processes group's mark and a started process's.
GROUP_MARK = "HIPWALK_TEST_GROUP"
PROCESS_MARK = "HIPWALK_TEST_PROCESS"


def process_alive(pid: int) -> bool:
    """The process exists and is not a zombie (exited, not yet reaped)."""
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def marked_processes(key: str, value: str) -> list[int]:
    """PIDs of live (not zombie) processes whose environment has ``key=value``."""
    needle = f"{key}={value}".encode()
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle in (entry / "environ").read_bytes().split(b"\0"):
                if process_alive(int(entry.name)):
                    pids.append(int(entry.name))
        except OSError:
            continue
    return pids


def python_program(pid: int) -> str | None:
    """The file name of the script a Python process runs (``sim_node``); None if the
    process is gone or not (yet) Python (a launcher such as ``setpriv`` before its exec)."""
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    if len(command) < 2 or "python" not in Path(command[0].decode(errors="replace")).name:
        return None
    return Path(command[1].decode(errors="replace")).name


def drain(node, count: Callable[[], int], quiet_s: float = 0.5, timeout_s: float = 60.0) -> None:
    """Spin ``node`` until ``count()`` (messages heard so far) stays the same for
    ``quiet_s`` of spinning: what its subscriptions had queued is taken, however far
    a loaded machine made this process lag (one spin_once takes one message).
    Bounded by ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        before = count()
        quiet_until = time.monotonic() + quiet_s
        while time.monotonic() < quiet_until:
            node.spin_once(timeout_sec=0.05)
        if count() == before:
            return


def read_json_lines(path: Path) -> list[dict]:
    """The complete JSON lines of a file another process may be appending to ([] if absent).

    A line is complete once its newline is there: a reader on a loaded machine
    can catch the writer mid-line (seen: an emulator's event line cut at
    character 125), and that tail is left for the next read.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return []
    return [json.loads(line) for line in text.split("\n")[:-1] if line.strip()]


def json_lines_of(script: str, argument: object, domain_id: int) -> list[dict]:
    """Run ``script`` in a fresh Python (ROS on ``domain_id``, this host only) with
    ``argument`` as JSON in argv[1]; its stdout's JSON lines."""
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_DOMAIN_ID": str(domain_id)}
    out = subprocess.run([sys.executable, "-c", script, json.dumps(argument)],
                         capture_output=True, text=True, timeout=120, check=True, env=env).stdout
    return [json.loads(line) for line in out.splitlines()]


def _cmdline(pid: int) -> str:
    try:
        return (Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
                .decode(errors="replace").strip())
    except OSError:
        return "?"


def wait_until(predicate: Callable[[], bool], timeout_s: float, spin: Callable[[], None] | None = None,
               what: str = "condition", explain: Callable[[], str] | None = None) -> None:
    """Spin (or sleep) until ``predicate()`` holds; AssertionError after ``timeout_s``.

    ``explain``: what the failure message adds (e.g. the processes' log tails).
    """
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            detail = f"\n{explain()}" if explain is not None else ""
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}{detail}")
        if spin is not None:
            spin()
        else:
            time.sleep(0.02)


#: How long a request may go unanswered before :func:`call_until_answered` sends it again, s.
RESEND_AFTER_S = 2.0


def call_until_answered(send: Callable[[], object], timeout_s: float, spin: Callable[[], None],
                        what: str, resend_after_s: float = RESEND_AFTER_S):
    """:func:`hipwalk_control.ros.services.call_until_answered`, an AssertionError at the bound.

    Only for requests whose repetition changes nothing: a refused parameter
    value, a value set again, the latching e-stop, a transition refused in the
    current state (see there why a first request can go unanswered).
    """
    from hipwalk_control.ros.services import call_until_answered as call

    answer = call(send, spin, timeout_s, resend_after_s)
    if answer is None:
        raise AssertionError(f"no answer within {timeout_s:.0f} s from {what}")
    return answer
