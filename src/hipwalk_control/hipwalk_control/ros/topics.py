"""Topic names and QoS of the hipwalk graph: the one place both are chosen.

Names are relative, so the same nodes run per leg under a namespace
(``/left/hip/force``) or un-namespaced for one leg (``/hip/force``).

QoS choices (README.md, "Topics and the node graph"):

* Sensor samples and joint states: **read best effort, keep last 1**
  (``SENSOR_QOS``, ``qos_profile_sensor_data`` depth 1). A late sample is
  worthless to a 1 kHz controller; retransmitting it would only delay the
  next one. **Published reliable, keep last 1000** (``SENSOR_PUBLISHER_QOS``):
  a best-effort reader (the controllers) still gets no retransmission, but a
  reliable one (the recorder) gets back what a loaded moment lost on the
  way. A best-effort writer gave the recorder no way to: on the loaded
  2-core machine it lost bursts of samples (47 in a row once, inside the
  test suite) while the controllers got every one.
* Commands (hip torque, valve command): **reliable, keep last 1, volatile**
  on the reading side. Reliable so that a command is not silently dropped on
  a loaded machine, depth 1 so that a command never queues behind a stale
  one: a slow reader gets the newest value, never an old backlog. The one
  exception is the force node's torque reader (``TORQUE_READER_QOS``, keep
  last ``PAIRING_WINDOW``): a torque is useful only with its own sample, so
  the force node must see every one to pair it.
* The valve command's writer keeps the last 1000 (``COMMAND_PUBLISHER_QOS``)
  and the lockstep sim reads it so (``LOCKSTEP_COMMAND_QOS``): the force node
  can send a second command for a sample it has answered (the safe state, when
  a wall-clock stall of the sim looks like sensor loss to it). With depth 1 on
  either side that second command replaced an answer the stalled sim had not
  yet taken, and the lockstep plant advanced on the safe state: the result
  depended on machine load. Deep on both sides, the sim takes the
  answer first and ignores what follows for the same sample.
* Controller state (``hip/force``, and ``hip/torque``, which is the
  trajectory controller's state as well as the force node's command):
  published reliable with keep last 1000 (1 s at 1 kHz), so that a recorder
  or monitor keeps every message across a scheduling hiccup. QoS depth is per endpoint:
  the force node still reads ``hip/torque`` with depth 1.
* ``/clock``: published reliable, keep last 1000, like the sensor streams:
  rclpy's time source reads it best effort and only ever uses the newest,
  a reliable reader (the recorder) gets back what a loaded moment lost.
  With keep last 1 a recorder stalled for 1 s lost ~650 of its 1000 clock
  messages while it kept every message of the deep topics
  (``bench/bench_recording.py --synthetic --stall 1 --stalls 2``).
"""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

SENSORS = "hip/sensors"
JOINT_STATES = "joint_states"
TORQUE = "hip/torque"
FORCE = "hip/force"
VALVE_COMMAND = "hip/valve_command"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
#: The node that publishes a leg's valve command (force_node, in the leg's namespace):
#: the sim and the driver report any other publisher of it (hipwalk_control.core.safety).
VALVE_COMMAND_WRITER = "force_controller"

def _reliable(depth: int) -> QoSProfile:
    """Reliable, volatile, keep last ``depth``: every profile here but the sensor reader's."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


#: A whole run's history for a listener (bringup's monitor, the recorder): 10 s at 1 kHz.
LISTENER_DEPTH = 10_000

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = _reliable(1)
STATE_QOS = _reliable(1000)
#: The sensor streams' writers: the controller state's profile (reliable, 1000 deep).
SENSOR_PUBLISHER_QOS = STATE_QOS
#: The valve command's writer: every command kept until each reliable reader has it.
COMMAND_PUBLISHER_QOS = STATE_QOS
#: The lockstep sim's valve command reader: the answer to a sample is the first
#: command for it, never replaced by one sent after it.
LOCKSTEP_COMMAND_QOS = STATE_QOS
#: Samples a force node keeps while their torque is on its way (a few periods are plenty).
PAIRING_WINDOW = 32
#: The force node's hip torque reader: reliable, as deep as its pairing window. The
#: torque for sample N can only pair with sample N; with depth 1 a force node that
#: takes its messages a period late finds torque N already replaced by N + 1 each
#: time, and never pairs (tests/test_pairing.py). Deep, it gets every torque and
#: answers each sample it took, however late it runs.
TORQUE_READER_QOS = _reliable(PAIRING_WINDOW)
#: A listener of the whole run (bringup's monitor): reliable, 10 s at 1 kHz deep, so
#: that a loaded moment of its process (its messages are taken in batches) never lets
#: DDS overwrite a message it has received but not yet handed on.
LISTENER_QOS = _reliable(LISTENER_DEPTH)
#: The sim's /clock writer: the controller state's profile (reliable, 1000 deep).
CLOCK_QOS = STATE_QOS


def leg_topic(leg: str, name: str) -> str:
    """Topic ``name`` of leg ``leg`` ('' for the un-namespaced single leg)."""
    return f"/{leg}/{name}" if leg else f"/{name}"


def valve_command_writer(leg: str) -> str:
    """The fully qualified name of leg ``leg``'s force controller ('' for the single leg)."""
    return leg_topic(leg, VALVE_COMMAND_WRITER)
