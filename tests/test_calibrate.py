"""calibrate end to end: the guided steps against the emulator, whose true calibration is known.

The emulator is given a calibration unlike driver.yaml's (other offsets and
gains for every sensor, another valve centre); the test answers each step
of ``calibrate`` on its stdin after putting the emulator's rig in the state
the step asks for (supply off, piston on an end stop, knee held, a gauge on
a chamber: its ``--control`` rig actions). The measured calibration must
match the true one within one count everywhere on the ADC, the valve's
centre within one DAC count, and ``bringup --hardware --params-file`` must
take the file and run.
"""
from __future__ import annotations

import socket
import subprocess
from pathlib import Path

import pytest
import serial
import yaml

from graph import Processes, wait_until
from hipwalk_control.ros.install_paths import executable
from hipwalk_control.core import params as P
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR, DRIVER_FILE
from hipwalk_driver.core import calibration as cal

LEG = "leg0"
#: The emulator's truth (driver.calibration.leg0).
TRUE = {
    "chamber_1_pressure": {"offset_pa": -25000.0, "gain_pa_per_count": 1020.0},
    "chamber_2_pressure": {"offset_pa": 15000.0, "gain_pa_per_count": 950.0},
    "piston_position": {"offset_m": -0.006, "gain_m_per_count": 1.15e-4},
    "knee_angle": {"offset_rad": -1.35, "gain_rad_per_count": 0.0027},
    "valve": {"offset_counts": -830.0, "gain_counts_per_a": 240000.0},   # centre 2050 counts
}
#: What calibrate starts from: driver.yaml with the V/I stage's gain (not measured) and a
#: valve centre 70 counts off the true one.
BASE_VALVE = {"offset_counts": -900.0, "gain_counts_per_a": 240000.0}
KNEE_RAD = -0.7
#: (prompt key, rig actions before the answer, answer).
SCRIPT = [
    ("leg0.ambient", ["supply off"], ""),
    ("leg0.ambient_pressure", [], ""),                     # actuator.yaml's, the emulator's too
    ("leg0.piston_retracted", ["piston 0 retracted"], ""),
    ("leg0.piston_extended", ["piston 0 extended"], ""),
    ("leg0.knee_stop", ["piston 0 free", "knee 0 stop"], ""),
    ("leg0.knee_angle", [f"knee 0 {KNEE_RAD}"], ""),
    ("leg0.knee_angle_value", ["knee 0 free"], f"{KNEE_RAD} rad"),
    ("leg0.gauge_1", ["gauge 0 1 500000"], ""),
    ("leg0.gauge_1_value", ["gauge 0 1 off"], "5 bar"),
    ("leg0.gauge_2", ["gauge 0 2 450000"], ""),
    ("leg0.gauge_2_value", ["gauge 0 2 off"], "450000 Pa"),
    ("leg0.valve", ["supply on"], ""),
]


def _driver_file(path: Path, leg0: dict) -> Path:
    document = yaml.safe_load(DRIVER_FILE.read_text())
    calibration = document["/**"]["ros__parameters"]["driver"]["calibration"]
    for sensor, values in leg0.items():
        calibration[LEG][sensor].update(values)
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """The emulator (true calibration, host lockstep) and calibrate's run against it.

    Each period of the emulator waits up to 0.5 s for the tool's command: the valve
    search judges flows from the set-points it commands, so a command that came a
    period late on a loaded machine (a hold of 0.03 s) moved the centre it found by
    a count and a half.
    """
    tmp = tmp_path_factory.mktemp("calibrate")
    processes = Processes(tmp)
    link, control = tmp / "arduino", tmp / "emulator.sock"
    truth = _driver_file(tmp / "true_driver.yaml", TRUE)
    base = _driver_file(tmp / "base_driver.yaml", {"valve": BASE_VALVE})
    output = tmp / "rig.yaml"
    sender = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        processes.start("hipwalk_driver", "arduino_emulator", "--link", str(link), "--control",
                        str(control), "--driver-config", str(truth), "--host-lockstep", "0.5")
        wait_until(lambda: "Ctrl-C to stop" in processes.output("arduino_emulator"), 120.0,
                   what="the emulator running")
        log = open(tmp / "calibrate.log", "w", encoding="utf-8")
        tool = subprocess.Popen(
            [str(executable("hipwalk_driver", "calibrate")), "--port", str(link), "--output",
             str(output), "--driver-config", str(base)],
            stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        try:
            text = lambda: (tmp / "calibrate.log").read_text(encoding="utf-8")  # noqa: E731
            for key, actions, answer in SCRIPT:
                wait_until(lambda key=key: f"[{key}]" in text() or tool.poll() is not None, 300.0,
                           what=f"calibrate's prompt {key}", explain=text)
                assert tool.poll() is None, text()
                for action in actions:
                    sender.sendto(action.encode(), str(control))
                tool.stdin.write(answer + "\n")
                tool.stdin.flush()
            wait_until(lambda: tool.poll() is not None, 300.0, what="calibrate to finish",
                       explain=text)
        finally:
            Processes.stop(tool)
            log.close()
        yield {"tool": tool, "log": text(), "output": output, "link": link,
               "processes": processes, "emulator_log": processes.output("arduino_emulator")}
    finally:
        sender.close()
        processes.stop_all()


def test_calibrate_finds_the_emulators_true_calibration_within_one_count(calibrated):
    log = calibrated["log"]
    assert calibrated["tool"].returncode == 0, log
    assert "Traceback" not in log
    assert "arduino_emulator: bad command" not in calibrated["emulator_log"]
    sections = P.load_sections([calibrated["output"]])
    measured = sections["driver"]["calibration"][LEG]
    for sensor, cls in cal._SENSOR_CLASSES.items():
        m = P.build_section(cls, measured[sensor], sensor)
        t = P.build_section(cls, TRUE[sensor], sensor)
        worst = max(abs(m.to_value(c) - t.to_value(c)) / abs(t.gain) for c in range(1024))
        assert worst <= 1.0, (sensor, worst, measured[sensor], log)
    centre_a = load_config(CONFIG_DIR).actuator.valve_current_center_a
    valve = measured["valve"]
    centre = valve["offset_counts"] + valve["gain_counts_per_a"] * centre_a
    true_centre = TRUE["valve"]["offset_counts"] + TRUE["valve"]["gain_counts_per_a"] * centre_a
    assert abs(centre - true_centre) <= 1.0, (centre, log)
    assert valve["gain_counts_per_a"] == BASE_VALVE["gain_counts_per_a"]  # kept, not measured


def test_the_file_says_when_where_and_which_board(calibrated):
    record = P.load_sections([calibrated["output"]])["calibration_record"]
    assert record["port"] == str(calibrated["link"])
    assert record["device"].startswith("/dev/pts/")
    # The emulator's identity frame (protocol version 1, no board of its own, its legs).
    assert record["board_identity"].startswith("protocol version 1,"), record["board_identity"]
    assert "1 leg(s), build" in record["board_identity"], record["board_identity"]
    assert isinstance(record["date_utc"], str) and record["date_utc"].endswith("+00:00")
    assert record["legs"] == 1
    assert 2000 < record[LEG]["valve_centre_counts"] < 2100


def test_a_busy_port_is_refused_in_one_line(calibrated, tmp_path):
    with serial.Serial(str(calibrated["link"]), exclusive=True):  # as the driver holds it
        result = subprocess.run(
            [str(executable("hipwalk_driver", "calibrate")), "--port", str(calibrated["link"]),
             "--output", str(tmp_path / "x.yaml")], capture_output=True, text=True,
            timeout=120, stdin=subprocess.DEVNULL)
    assert result.returncode == 2, result
    assert result.stderr.count("\n") == 1 and "is driver_node or bringup using it" in \
        result.stderr, result.stderr
    assert not (tmp_path / "x.yaml").exists()


def test_bringup_hardware_takes_the_calibration_file(calibrated):
    processes = calibrated["processes"]
    bringup = processes.start("hipwalk_bringup", "bringup", "--hardware", "--port",
                              str(calibrated["link"]), "--params-file",
                              str(calibrated["output"]), "--duration", "2", "--settle", "1",
                              "--quiet")
    wait_until(lambda: bringup.poll() is not None, 300.0, what="bringup to finish")
    output = processes.output("bringup")
    assert bringup.returncode == 0, output
    assert "Traceback" not in output
    assert "duration 2 s reached" in output, output

