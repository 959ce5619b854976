# The guided calibration of the rig (hipwalk_driver's `calibrate` tool,
# src/hipwalk_driver/hipwalk_driver/tools/calibrate.py): how long each step
# measures, and what it refuses as physically impossible. Read by that tool
# alone (hipwalk_driver.core.rig_calibration.load_settings); times count Arduino
# samples (control.rate_hz), not the host's clock. Type, unit, range and
# description of every key: parameters.schema.yaml (section calibrate).
/**:
  ros__parameters:
    calibrate:
      first_frame_timeout_s: 5.0      # no valid sensor frame from the port within this (wall clock): refused
      settle_s: 0.5                   # after each step's Enter, samples discarded while the rig settles, s
      average_s: 1.0                  # samples averaged per step (mean and 1-sigma noise reported), s
      min_span_counts: 50.0           # two calibration points closer than this (ADC counts): refused
      max_noise_fraction: 0.05        # a point's noise (1 sigma) above this share of the span: refused
      # Valve centre: with the supply on, the current is stepped around
      # actuator.valve_current_center_a until both chamber pressures start
      # to move; the centre is the middle of the no-flow band found.
      valve_search_a: 0.0015          # half-width of the search around the nominal centre current, A
      valve_coarse_step_a: 0.00006    # coarse step of the search, A (the fine step is one DAC count)
      valve_precondition_s: 0.5       # held at one end of the search first: the chambers filled one way, s
      valve_settle_s: 0.02            # after each step of the command, before measuring (spool settling), s
      valve_coarse_window_s: 0.05     # measuring window of a coarse probe, s
      valve_fine_window_s: 0.5        # measuring window of a fine probe, s
      valve_edge_samples: 50          # samples averaged at each end of a window to see the pressures move
      valve_flow_counts: 3.0          # a chamber pressure moving this many ADC counts in a window: flow
      valve_retries: 3                # valve made safe by the Arduino during a search: searched again up to this often
