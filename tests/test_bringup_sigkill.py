"""bringup killed with SIGKILL: no process of its run survives it, the valves go safe.

bringup starts every child with the parent-death signal (SIGTERM, hipwalk_bringup.ros.children):
the kernel sends it the moment bringup dies, and each child stops as on Ctrl-C. The
bound is the product's promise: every process of the run gone 5 s after the kill
(measured here: 1.1-1.4 s with two busy loops on the cores, of which 1 s is the nodes'
bounded wait for their readers' acknowledgements, spin.FLUSH_AFTER_SIGNAL_S).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from hipwalk_bringup.ros import bag_reader
from hipwalk_control.core.config import driver_section, load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import HipTorque

from graph import Recorder, python_program, read_json_lines, wait_until

#: What bringup promises: every process of its run gone this long after bringup died, s.
ORPHAN_BOUND_S = 5.0
WATCHDOG_MS = float(driver_section(CONFIG_DIR)["watchdog_ms"])
PERIOD_MS = load_config(CONFIG_DIR).control.period_s * 1e3


def _kill(processes, bringup) -> list[str]:
    """SIGKILL bringup; the programs of its run that were running; every one gone within the bound."""
    programs = sorted(filter(None, map(python_program, processes.tree(bringup))))
    killed = time.monotonic()
    os.kill(bringup.pid, signal.SIGKILL)
    bringup.wait(timeout=60.0)
    wait_until(lambda: not processes.tree(bringup), ORPHAN_BOUND_S,
               what=f"every process of the killed bringup's run gone ({programs})")
    print(f"\nkill -9 bringup: every process of its run gone {time.monotonic() - killed:.2f} s "
          f"later (wall clock, printed only)")
    return programs


def test_sigkill_of_bringup_stops_every_child_and_the_recorder_closes_its_bag(
        processes, ros_node, tmp_path):
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup", "--quiet", "--record", str(tmp_path),
                              "--bag-name", "killed")  # lockstep, until stopped
    wait_until(lambda: len(torque.messages) > 500, 120.0, ros_node.spin_once, "the graph running")
    programs = _kill(processes, bringup)
    ros_node.destroy_subscription(torque.subscription)
    assert programs == ["bringup", "controllers_node", "record", "sim_node"], programs
    # The recorder took SIGTERM as Ctrl-C: a closed bag, read by rosbags' indexed reader.
    bag = bag_reader.read_bag(tmp_path / "killed")
    assert "recovered" not in bag.metadata and bag.metadata["message_count"] > 0
    assert json.loads(bag.custom_data["hipwalk.recorder"])["stopped_by"] == "SIGTERM"
    sequences = [m.sequence for m in bag.topics["/hip/torque"].messages]
    assert len(sequences) > 500 and sequences == sorted(set(sequences)) and sequences[0] == 0


def test_sigkill_of_bringup_on_hardware_leaves_the_valve_safe(processes, tmp_path):
    """On the Arduino (the emulator, in host lockstep: its clock is the plant's).

    The driver, stopping on its SIGTERM, clears the enable bits (reason
    ``disabled``); a driver that could not would leave it to the Arduino's
    watchdog (reason ``watchdog``, within one period of ``driver.watchdog_ms``).
    """
    link, events_path = tmp_path / "arduino", tmp_path / "events.jsonl"
    emulator = processes.start("hipwalk_driver", "arduino_emulator", "--link", str(link),
                               "--events", str(events_path), "--host-lockstep", "0.03")
    wait_until(link.is_symlink, 60.0, what="the emulator's pty")

    def events() -> list[dict]:
        return [e for e in read_json_lines(events_path)
                if e.get("event") in ("safe", "active")]

    bringup = processes.start("hipwalk_bringup", "bringup", "--hardware", "--port", str(link),
                              "--quiet")  # until stopped
    wait_until(lambda: any(e["event"] == "active" for e in events()), 120.0,
               what="the valve commanded")
    killed_ns = time.monotonic_ns()
    programs = _kill(processes, bringup)
    assert programs == ["bringup", "controllers_node", "driver_node"], programs
    # Nothing commands the valve any more: safe, and it stays safe.
    wait_until(lambda: (events() or [{}])[-1].get("event") == "safe"
               and events()[-1]["wall_ns"] > killed_ns, 60.0, what="the valve safe")
    last = events()[-1]
    assert last["reason"] in ("watchdog", "disabled"), last
    if last["reason"] == "watchdog":  # on the emulator's clock: the watchdog, one period at most
        assert WATCHDOG_MS < last["elapsed_ms"] <= WATCHDOG_MS + PERIOD_MS + 1e-9, last
    print(f"kill -9 bringup --hardware: valve safe ({last['reason']}) {last['elapsed_ms']:.1f} ms "
          f"on the emulator's clock after the last command, "
          f"{(last['wall_ns'] - killed_ns) * 1e-6:.0f} ms (wall) after the kill")
    assert emulator.poll() is None  # the Arduino is not the run's


# A process whose stop flag gets a second SIGTERM while the first one's handler is
# inside Event.set(), holding the event's lock: what the parent-death signal does,
# sent again as each thread of the killed bringup ends.
_SECOND_SIGNAL_INSIDE_SET = """
import os, signal, threading
from hipwalk_control.ros.spin import StopSignals

class SignalledWhileSetting(threading.Event):
    def set(self):
        with self._cond:  # as threading.Event.set holds it
            os.kill(os.getpid(), signal.SIGTERM)
            sum(range(1000))  # byte codes: the second signal's handler runs here
            self._flag = True
            self._cond.notify_all()

stop = StopSignals().install()
stop.event = SignalledWhileSetting()
os.kill(os.getpid(), signal.SIGTERM)
sum(range(1000))
print("stopped by", stop.reason, stop.is_set(), flush=True)
"""


def test_a_second_stop_signal_inside_the_first_ones_handler_is_harmless():
    """Without the guard the handler waited for its own lock for ever (seen: a sim left
    running after bringup's kill -9, its main thread in StopSignals five handlers deep)."""
    result = subprocess.run([sys.executable, "-c", _SECOND_SIGNAL_INSIDE_SET],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "stopped by SIGTERM True", result.stdout
