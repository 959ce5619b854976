"""bringup --hardware on the real firmware binary: the compiled sketch under simavr.

Like test_graph_hardware.py, but the port is the pty of ``arduino_simavr``
(hipwalk_driver/core/simavr.py): the Uno build of firmware/ runs on a simulated
ATmega328P at 16 MHz, its ADC fed from the plant and its valve DAC (read off
the simulated SPI bus) driving the plant, in lockstep on the simulated clock,
each period held until the driver's command is on the pty (--host-lockstep;
see docs/PROTOCOL.md). The real driver, the real controllers and the real
firmware close the loop; the gait must track.
"""
from __future__ import annotations

from graph import wait_until
from test_firmware_avr import build_board, harness_built  # noqa: F401 (fixture)
from test_graph_hardware import _metric, run_hardware_bringup


def test_bringup_drives_the_real_firmware_binary_and_the_gait_tracks(processes, harness_built,  # noqa: F811
                                                                     tmp_path):
    build_board("uno")
    link = tmp_path / "arduino"
    # Host lockstep: each period waits for the driver's command (at most 0.05 s, below the
    # driver's stall timeout), so the loop closes within one simulated period however loaded
    # this shared machine is, and controllers still starting cost simulated milliseconds.
    arduino = processes.start("hipwalk_driver", "arduino_simavr", "--board", "uno",
                              "--link", str(link), "--host-lockstep", "0.05")
    wait_until(lambda: "Ctrl-C to stop" in processes.output("arduino_simavr"), 60.0,
               what="the simulated Arduino running")
    assert link.is_symlink()
    output, bringup = run_hardware_bringup(processes, link, 300.0)
    # 3 s on the Arduino's clock: the firmware sends all 3000 (tests/test_firmware_avr.py) and,
    # held in lockstep with the host, each is answered before the next is sampled (bringup
    # counts the samples both controllers answered; they take only the newest, SENSOR_QOS).
    samples = _metric(output, "samples received")
    assert 2500 < samples <= 3001, output
    # Untracked the RMS error would be the gait's own, 0.21 rad.
    rms = _metric(output, "RMS theta1 error after settling")
    print(f"\nreal firmware under simavr: {samples:.0f} samples in 3 s, RMS theta1 error "
          f"{rms:.4f} rad")
    assert rms < 0.1, output
    wait_until(lambda: not processes.tree(bringup), 10.0, what="no process left behind")
    assert arduino.poll() is None
