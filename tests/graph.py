"""Helpers for graph tests: real node processes on a private ROS domain.

Every test session picks its own random ROS_DOMAIN_ID (conftest.py) and
keeps discovery on localhost, so two runs on one machine never see each
other. Every process a test starts is stopped by that test (SIGINT, a
bounded wait, then SIGKILL), also when the test fails.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"


def executable(package: str, name: str) -> Path:
    """``install/<package>/lib/<package>/<name>``, where ``ros2 run`` looks too."""
    path = INSTALL / package / "lib" / package / name
    if not path.exists():
        raise FileNotFoundError(f"{path} is not installed; run `make setup`")
    return path


class Processes:
    """Processes started by one test; :meth:`stop_all` ends every one."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.running: list[tuple[str, subprocess.Popen]] = []

    def start(self, package: str, name: str, *args: str, label: str | None = None,
              env: dict | None = None) -> subprocess.Popen:
        label = label or name
        log = open(self.log_dir / f"{label}.log", "w", encoding="utf-8")
        process = subprocess.Popen(
            [str(executable(package, name)), *args],
            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env={**os.environ, **(env or {})},
            start_new_session=True,  # its own process group: a signal reaches its children
        )
        self.running.append((label, process))
        return process

    def output(self, label: str) -> str:
        return (self.log_dir / f"{label}.log").read_text(encoding="utf-8", errors="replace")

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
        for _, process in reversed(self.running):
            self.stop(process)
        self.running.clear()


def wait_until(predicate: Callable[[], bool], timeout_s: float, spin: Callable[[], None] | None = None,
               what: str = "condition") -> None:
    """Spin (or sleep) until ``predicate()`` holds; AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        if spin is not None:
            spin()
        else:
            time.sleep(0.02)
