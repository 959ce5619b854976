# Arduino driver (hipwalk_driver): serial link, failsafe, command limits and
# calibration. Protocol and byte budget: docs/PROTOCOL.md. Loaded by
# hipwalk_driver.core.calibration.load_driver_config; the driver node declares every
# key as a ROS parameter `driver.<key>` (this file gives the defaults, so
# `--params-file my_rig.yaml` or `-p driver.port:=/dev/ttyUSB0` override them).
# Type, unit, range and description of every key: parameters.schema.yaml
# (section driver); the comments here are notes for the reader.
# Not one of params.CONFIG_FILES: only the driver and the emulator read it.
/**:
  ros__parameters:
    driver:
      port: /dev/ttyACM0              # serial device; a udev symlink (/dev/serial/by-id/...) survives replugging
      baud: 1000000                   # 8N1; 1 kHz frames of 2 legs need 400 kbit/s, 115200 cannot carry them
      watchdog_ms: 50                 # a leg's valve goes to its safe state after this long without a valid command (<= 50)
      stall_timeout_ms: 100.0         # port open but no valid sensor frame for this long: stream stalled (ERROR)
      late_frame_ms: 5.0              # a frame received this much later than the least delay seen counts as late
      late_warn_fraction: 0.01        # WARN when more than this share of a diagnostics window's frames were late
      reconnect_initial_s: 0.1        # first retry delay after the port was lost or failed to open
      reconnect_max_s: 2.0            # the retry delay doubles per failure up to this
      identity_timeout_ms: 3000.0     # port open but no identity frame from the firmware for this long: refused (ERROR)
      firmware_build_id: ""           # 16 hex digits: refuse any other build (flash prints it); "": any build of this protocol version
      diagnostics_period_s: 1.0       # /diagnostics period; the WARN counters count over this window
      adc_bits: 10                    # Arduino ADC resolution: sensor counts 0 .. 1023
      dac_bits: 12                    # valve DAC resolution (MCP4922): set-points 0 .. 4095
      # Command limits: a valve current outside is clamped (and logged); NaN or
      # infinity sends the leg to its safe state instead. 4..20 mA current loop.
      current_min_a: 0.004            # lowest valve current sent, A
      current_max_a: 0.020            # highest valve current sent, A
      # Calibration per leg slot of the Arduino: leg0 is the first entry of the
      # node's `legs` parameter (inputs A0-A3, DAC channel A), leg1 the second
      # (A4-A7, DAC channel B). Sensors: value = offset + gain * counts.
      # Valve: counts = offset + gain * current. These defaults describe the
      # simulated rig (sim.yaml `sensors`: 0..10 bar absolute, 0..100 mm,
      # -1.5..1.5 rad on the 10-bit ADC) and a V/I stage mapping DAC 0..4095
      # onto 4..20 mA; replace them with the measured calibration of your rig.
      calibration:
        leg0:
          chamber_1_pressure:
            offset_pa: 0.0            # absolute pressure at 0 counts, Pa
            gain_pa_per_count: 977.5171065493646   # 1.0e6 Pa / 1023 counts
          chamber_2_pressure:
            offset_pa: 0.0
            gain_pa_per_count: 977.5171065493646
          piston_position:
            offset_m: 0.0             # piston position at 0 counts, m from retracted
            gain_m_per_count: 9.775171065493646e-05   # 0.1 m / 1023 counts
          knee_angle:
            offset_rad: -1.5          # knee angle at 0 counts, rad
            gain_rad_per_count: 0.002932551319648094  # 3.0 rad / 1023 counts
          valve:
            offset_counts: -1023.75   # DAC counts at 0 A (4 mA -> 0 counts)
            gain_counts_per_a: 255937.5   # 4095 counts / 0.016 A
        leg1:
          chamber_1_pressure:
            offset_pa: 0.0
            gain_pa_per_count: 977.5171065493646
          chamber_2_pressure:
            offset_pa: 0.0
            gain_pa_per_count: 977.5171065493646
          piston_position:
            offset_m: 0.0
            gain_m_per_count: 9.775171065493646e-05
          knee_angle:
            offset_rad: -1.5
            gain_rad_per_count: 0.002932551319648094
          valve:
            offset_counts: -1023.75
            gain_counts_per_a: 255937.5
