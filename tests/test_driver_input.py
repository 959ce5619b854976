"""driver_node fed frames the Arduino must never send: they are refused, counted, reported.

A scripted Arduino on a pseudo-terminal (this test's thread, no plant)
sends every frame twice, and every tenth frame with an ADC count of 65535
(10-bit ADC: 0..1023). driver_node must publish each other frame once,
never the out-of-range ones, and report both on /diagnostics with the
counts. The frame-by-frame rules are in
src/hipwalk_driver/test/test_link.py; this checks them through the node.
"""
from __future__ import annotations

import os
import threading
import tty

from diagnostic_msgs.msg import DiagnosticArray

from hipwalk_control.ros import topics
from hipwalk_driver.core import codec
from hipwalk_driver.core.calibration import load_driver_config
from hipwalk_msgs.msg import HipSensors

from graph import wait_until
from source_tree import DRIVER_FILE

LINK_STATUS = "arduino_driver: serial link"
GOOD_COUNTS = (512, 512, 512, 512)
BAD_COUNTS = (65535, 512, 512, 512)


class ScriptedArduino:
    """A pty streaming ``frames(k)`` every millisecond, and its identity (this host's protocol
    version, one leg) every 20 ms so the driver takes it; what the host sends is discarded."""

    def __init__(self, link, frames) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        os.symlink(os.ttyname(self.slave), link)
        self._frames = frames
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="scripted_arduino", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        k = 0
        while not self._stop.wait(0.001):
            try:
                identity = [codec.IdentityFrame(codec.PROTOCOL_VERSION, codec.BOARD_OTHER, 1, 0)]
                os.write(self.master, b"".join(codec.encode(f) for f in
                                               (identity if k % 20 == 0 else []) + self._frames(k)))
            except BlockingIOError:
                pass  # nobody reading yet: the frames of this period are lost
            try:
                os.read(self.master, 4096)
            except BlockingIOError:
                pass
            k += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        os.close(self.master)
        os.close(self.slave)


def twice_and_every_tenth_out_of_range(k: int) -> list[codec.SensorFrame]:
    frame = codec.SensorFrame(seq=k, t_us=k * 1000, status=codec.STATUS_CONFIGURED, safe_mask=1,
                              watchdog_mask=0, rx_errors=0, cmd_seq=0,
                              legs=(BAD_COUNTS if k % 10 == 5 else GOOD_COUNTS,))
    return [frame, frame]


def test_driver_refuses_out_of_range_counts_and_duplicates_and_reports_them(processes, ros_node,
                                                                           tmp_path):
    link = tmp_path / "arduino"
    arduino = ScriptedArduino(link, twice_and_every_tenth_out_of_range)
    samples: list[HipSensors] = []
    link_status: list = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        link_status.extend(s for s in msg.status if s.name == LINK_STATUS)

    sensors = ros_node.create_subscription(HipSensors, "/hip/sensors", samples.append,
                                           topics.STATE_QOS)
    diagnostics = ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                               on_diagnostics, topics.STATE_QOS)
    try:
        driver = processes.start("hipwalk_driver", "driver_node", "--ros-args",
                                 "-p", f"driver.port:={link}")
        wait_until(lambda: len(samples) >= 200, 120.0, ros_node.spin_once, "200 samples")
        # A report of a streaming link: one made while the scripted Arduino was held up
        # by a busy machine says "stream stalled" and is an ERROR for that reason.
        reports = len(link_status)
        wait_until(lambda: len(link_status) > reports + 1
                   and streaming_reports(link_status[reports + 1:]), 120.0, ros_node.spin_once,
                   "a report of the refused and duplicate frames while streaming",
                   explain=lambda: [s.message for s in link_status[-3:]])
        assert driver.poll() is None, processes.output("driver_node")
    finally:
        ros_node.destroy_subscription(sensors)
        ros_node.destroy_subscription(diagnostics)
        arduino.close()
    sequences = [s.sequence for s in samples]
    assert len(set(sequences)) == len(sequences), "a duplicate was published"
    assert not [k for k in sequences if k % 10 == 5], "an out-of-range frame was published"
    highest = load_driver_config(DRIVER_FILE).calibration[0].to_si((1023,) * 4)
    assert all(s.chamber_1_pressure_pa <= highest[0] for s in samples)
    reported = streaming_reports(link_status)
    assert reported[-1].level[0] == 1, [s.message for s in link_status]  # WARN, not ERROR
    values = {v.key: v.value for v in link_status[-1].values}
    assert int(values["adc_out_of_range"]) >= 15 and int(values["duplicate_frames"]) >= 150
    assert (values["arduino_resets"], values["stale_frames"]) == ("0", "0")
    output = processes.output("driver_node")
    assert "Traceback" not in output and "restarted" not in output, output


def streaming_reports(link_status: list) -> list:
    """The link reports that name the refused and the duplicate frames, link not stalled."""
    return [s for s in link_status
            if "frame(s) refused, ADC count out of range (leg 0 chamber_1_pressure count "
               "65535 outside the 10-bit ADC range 0..1023)" in s.message
            and "duplicate and 0 stale frame(s) dropped" in s.message
            and "stream stalled" not in s.message]
