# The rig check (hipwalk_driver's `rig_check` tool,
# src/hipwalk_driver/hipwalk_driver/tools/rig_check.py): the limits of its pass/fail table.
# Every time is on the Arduino's clock (the frames' t_us) unless it says "wall
# clock": a loaded host must not fail a healthy rig. Loaded by
# hipwalk_driver.core.rig_check.load_limits; a --params-file with a rig_check section
# overrides these keys. Type, unit, range and description of every key:
# parameters.schema.yaml (section rig_check). The calibration is driver.yaml's,
# the watchdog bound driver.watchdog_ms + one period of control.rate_hz, the
# sensor ranges sim.yaml's `sensors` (hipwalk_control.core.safety.sample_limits).
/**:
  ros__parameters:
    rig_check:
      connect_timeout_s: 5.0          # wall clock: the first configured frame within this (a USB Arduino resets when the port opens, ~2 s)
      frame_timeout_s: 2.0            # wall clock: no frame for this long ends the check (stream lost)
      rest_frames: 500                # frames at rest, valves safe, for the sensor and stream lines
      sensor_noise_max_counts: 4.0    # a sensor at rest: standard deviation at most this, ADC counts
      rate_tolerance: 0.005           # the Arduino's sample rate within this fraction of control.rate_hz
      jitter_max_us: 50.0             # every sample instant within this of the mean period's grid, us
      frames_lost_max_fraction: 0.01  # frames lost (sequence gaps) or flagged OVERRUN: at most this share
      enable_frames: 20               # frames of centred (no flow) commands that enable the valves before the watchdog and e-stop tests
      watchdog_wait_ms: 150.0         # the watchdog test waits this long for the safe state, ms
      watchdog_slack_ms: 0.5          # the watchdog bound beyond watchdog_ms + one period: the firmware checks after the sample's ADC conversion and frame (docs/PROTOCOL.md "Failsafe": (50, 51.5] ms on the chip), ms
      estop_safe_max_ms: 3.0          # the e-stop (enable bits cleared) and the reset show within this, ms
      estop_hold_frames: 20           # frames of stale set-points (enable bit set, fresh bit clear) a stopped leg must ignore
      valve_step_a: 0.0003            # the direction test's valve current off the centre (actuator.valve_current_center_a), A
      valve_time_max_s: 0.5           # longest a direction test drives the valve, s
      valve_travel_m: 0.005           # a direction test stops once the piston moved this far, m
      valve_end_margin_m: 0.01        # ... or came this close to an end of the stroke, m
      valve_min_travel_m: 0.002       # a direction passes if the piston moved the expected way by more than this, m ...
      valve_noise_factor: 10.0        # ... and by more than this many times the piston's noise at rest
      settle_frames: 100              # frames with the valves safe after each direction test
