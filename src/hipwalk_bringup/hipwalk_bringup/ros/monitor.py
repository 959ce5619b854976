"""Monitor: bringup's listener of the controllers' messages.

It subscribes every leg's ``hip/torque`` and ``hip/force`` and hands each
message to a :class:`hipwalk_bringup.core.leg_metrics.RunningRecord`, which aligns
them by sample and computes the metrics (the same as the offline
simulator's and the report's) as the run goes, in bounded memory.

The messages are taken in batches, every :data:`TAKE_PERIOD_S` by a thread
of the monitor's own (:meth:`Monitor.yield_cpu` puts it under SCHED_IDLE),
not one callback per message: at 1 kHz a callback per message woke bringup 2000
times a second per leg, and on two cores those wake-ups land on the core
the loop needs (realtime, one leg, 20 s: missed deadlines 14-42 % with a
callback per message, 8-14 % batched; CHANGELOG.md).
The subscriptions belong to a node that no executor spins, so nothing calls
their callbacks; the readers keep what arrives (``LISTENER_QOS``: 10 000
deep, 10 s at 1 kHz) until the monitor's batch thread takes it.

Each message is taken serialized and decoded by rosbags (the library the
bags are written with, :func:`hipwalk_bringup.ros.typestore.hipwalk_typestore`):
about 9 us a message instead of 18-23 us for rclpy's take into a message
object. A batch is a burst of CPU on a core the loop needs, and its length
showed in the loop's missed deadlines at the batch period
(CHANGELOG.md).
"""
from __future__ import annotations

import os
import sys
import threading
import time
from typing import Any, Callable

import rclpy
from rclpy.node import Node

from hipwalk_bringup.ros.typestore import hipwalk_typestore
from hipwalk_bringup.core.leg_metrics import RunningRecord
from hipwalk_control.ros import topics
from hipwalk_control.core.params import Config
from hipwalk_msgs.msg import ForceState, HipTorque

#: How often the monitor takes what its subscriptions hold, s (far below the
#: readers' second of history at 1 kHz).
TAKE_PERIOD_S = 0.05


class Monitor(Node):
    """Subscribes every leg's controller state topics into ``self.record``."""

    def __init__(self, legs: list[str], config: Config, settle_s: float,
                 time_axis: str = "sequence", take_period_s: float = TAKE_PERIOD_S) -> None:
        super().__init__("bringup_monitor")
        self.record = RunningRecord(legs, config, settle_s, time_axis)
        # Not added to an executor: its subscriptions only hold messages for take_all.
        self._inbox = rclpy.create_node("bringup_monitor_inbox", context=self.context,
                                        start_parameter_services=False)
        self._controller_subs: list[tuple[Any, str, Callable[[Any], None]]] = []
        self.taken = 0  # messages handed to the record so far
        self._decode = hipwalk_typestore().deserialize_cdr
        for leg in legs:
            for msg_type, name, handler in (
                    (HipTorque, topics.TORQUE, lambda m, l=leg: self.record.on_torque(l, m)),
                    (ForceState, topics.FORCE, lambda m, l=leg: self.record.on_force(l, m))):
                sub = self._inbox.create_subscription(msg_type, topics.leg_topic(leg, name),
                                                      _never_called, topics.LISTENER_QOS)
                self._controller_subs.append((sub, _type_name(msg_type), handler))
        self._stop_taking = threading.Event()
        self._taker = threading.Thread(target=self._take_until_stopped, args=(take_period_s,),
                                       name="monitor_take", daemon=True)
        self._taker.start()

    def _take_until_stopped(self, period_s: float) -> None:
        try:
            while not self._stop_taking.wait(period_s):
                self.take_all()
        except Exception as exc:  # noqa: BLE001 - said, not lost with a daemon thread
            print(f"bringup: the monitor stopped taking messages: {type(exc).__name__}: {exc}",
                  file=sys.stderr, flush=True)

    def yield_cpu(self) -> str:
        """Run the thread that takes the batches under SCHED_IDLE; says what was done.

        On the wall clock a batch is a burst of a few ms on a core the loop
        needs, and under the normal policy the loop's process waited for it
        (a scheduler trace: ~1 ms; docs/BENCHMARKS.md). A SCHED_IDLE thread
        mostly gives way to normal ones; not always: under the kernel's EEVDF
        scheduler it is a low weight, not a lower class, and a loop thread
        that has just run can wait for it for up to ~1 ms (docs/BENCHMARKS.md,
        "Where the time goes"). Only this thread: the rest of bringup (the e-stop call,
        the DDS threads that receive) keeps the normal policy. It counts
        only against processes in bringup's session (the kernel's
        autogroups): bringup's children are (:mod:`hipwalk_bringup.ros.children`).
        Linux only; elsewhere, or if refused, nothing changes.
        """
        if not hasattr(os, "SCHED_IDLE"):
            return "the monitor's scheduling unchanged (no SCHED_IDLE on this platform)"
        try:
            os.sched_setscheduler(self._taker.native_id, os.SCHED_IDLE, os.sched_param(0))
        except OSError as exc:
            return f"the monitor's scheduling unchanged ({exc})"
        return "the monitor takes its batches under SCHED_IDLE"

    def stop_taking(self) -> None:
        """End the batch thread (then :meth:`take_all` takes what is left)."""
        self._stop_taking.set()
        if self._taker.is_alive():
            self._taker.join()

    def take_all(self) -> int:
        """Hand every message the subscriptions hold to the record; returns how many."""
        taken = 0
        decode = self._decode
        for sub, type_name, handler in self._controller_subs:
            while True:
                with sub.handle:
                    item = sub.handle.take_message(sub.msg_type, True)  # raw: CDR bytes
                if item is None:
                    break
                handler(decode(item[0], type_name))
                taken += 1
        self.taken += taken
        return taken

    def wait_for_last(self, index: int, timeout_s: float, quiet_s: float | None = None) -> bool:
        """Wait until every leg's messages of sample ``index`` are in; True if they came.

        Bounded by ``timeout_s``; with ``quiet_s``, it also stops once nothing has
        been taken for that long (on the wall clock the last sample may be lost).
        A fixed pause instead lost the tail of a lockstep run on a loaded machine
        (1859 of 2000 samples).
        """
        deadline = time.monotonic() + timeout_s
        taken, last_change = self.taken, time.monotonic()
        while not self.record.heard_through(index):
            now = time.monotonic()
            if self.taken != taken:
                taken, last_change = self.taken, now
            if now > deadline or (quiet_s is not None and now - last_change > quiet_s):
                return False
            time.sleep(0.02)
        return True

    def connected(self) -> bool:
        """Every controller topic of every leg has its publisher."""
        return all(sub.get_publisher_count() > 0 for sub, _, _ in self._controller_subs)

    def destroy_node(self) -> None:
        self.stop_taking()
        self._inbox.destroy_node()
        super().destroy_node()


def _type_name(msg_type: type) -> str:
    """``pkg/msg/Name`` of a generated message class (rosbags' type name)."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _never_called(_message: Any) -> None:
    """The inbox's callbacks: no executor spins the inbox (see the module docstring)."""
