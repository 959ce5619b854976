# Controller gains (SI units).
/**:
  ros__parameters:
    trajectory:
      # s = dtheta1 - dtheta1r, dtheta1r = dtheta1d - lambda (theta1 - theta1d)
      lambda_per_s: 20.0              # lambda <= rate/5 (Slotine & Li)
      boundary_layer_radps: 0.5       # Phi, |e| <= Phi/lambda inside the layer
      # eta must dominate what the model leaves out: with the knee locked on its
      # stop the leg is one link and the free-knee model misses M12 G2/M22
      # (~0.33 N m at theta1 = -0.3 rad), plus Coulomb friction (~0.14 N m).
      eta_nm: 0.8                     # eta > 0, sliding condition margin (tuned on the full plant, offline_sim)
      model_error_fraction: 0.2       # K = fraction * |M th1r'' + C th1r' + G| + eta (eq 23)
      # Model error of the controller's model (eqs 26-28): Mhat = 0.9 M etc.
      mass_factor: 0.9                # Mhat = mass_factor * Mtilde (eq 26)
      coriolis_factor: 0.8            # Chat = coriolis_factor * Ctilde (eq 27)
      gravity_factor: 0.9             # Ghat = gravity_factor * Gtilde (eq 28)
      leg_model: physical             # controller's leg model: physical | paper
      # Which law: the paper's SMC (eqs 19-28, the reference) or the knee-stop-aware
      # hybrid of hipwalk_control.core.hybrid_smc (locked-knee model at the stop, hip
      # momentum across the impact). The fields below are the hybrid's only.
      controller: paper               # trajectory controller: paper | hybrid
      # The knee sensor resolves 3 rad in 10 bits (2.9 mrad per count, 1 mrad noise):
      # detect the stop with two counts to enter and seven to leave (hysteresis),
      # against the knee's measured extension limit L (not the calibrated angle).
      knee_lock_enter_rad: 0.006      # hybrid: knee on its stop once theta2 >= L - this, rad
      knee_lock_exit_rad: 0.02        # hybrid: knee off its stop once theta2 < L - this, rad
      knee_lock_rate_radps: 3.0       # hybrid: not on the stop while flexing faster than this, rad/s
      # L follows the knee up slowly (an impact overshoots by ~0.02 rad for a few ms)
      # and down more slowly still (a free phase lasts up to 2 s in the stroll).
      knee_limit_rise_radps: 0.5      # hybrid: L follows a knee beyond it at most this fast, rad/s
      knee_limit_decay_radps: 0.03    # hybrid: L relaxes towards a knee below it this fast, rad/s
      knee_stop_absent_rad: 0.08      # hybrid: L this far beyond robot.knee_stop_angle_rad: no stop, rad
      knee_arrive_radps: 0.5          # hybrid: a knee extending faster than this arrives at L, rad/s
      knee_rest_radps: 1.0            # hybrid: an arrived knee slower than this at L rests there, rad/s
      knee_rest_s: 0.01               # hybrid: resting this long confirms the stop (until then: the paper's law), s
      impact_horizon_s: 0.05          # hybrid: knee impact predicted within this: track the hip momentum, s
      locked_lambda_per_s: 15.0       # hybrid: lambda of the momentum form (knee on its stop or about to hit it), 1/s
      reach_rate_per_s: 5.0           # hybrid: extra reaching rate for |s| beyond the layer, 1/s (0: none)
      integral_gain_per_s2: 100.0     # hybrid: integral action inside the layer, one torque bias per knee state, 1/s^2 (0: none)
    force:
      # s = P1 A1 - P2 A2 - Pa Ar - beta x' - Fd (eq 30)
      # Inside the layer s' = -(Kv/Phi) s: Kv/Phi = 200 1/s keeps the loop well
      # damped with the neglected spool (100 Hz), tube delay (~0.9 ms) and 1 kHz
      # hold; Kv/Phi >= ~400 1/s limit-cycles (test_force_smc.py).
      kv_npers: 3000.0                # Kv, sliding gain on ds/dt (reaching rate)
      boundary_layer_n: 15.0          # Phi
    control:
      rate_hz: 1000.0                 # control rate, Hz (one sensor sample and one command per period)
      sensor_timeout_s: 0.1           # controllers: no fresh sensor sample for this long is sensor loss (stop commanding), s
      # Needs root, CAP_SYS_NICE or an rtprio limit; without, bringup says so and runs on
      # under the normal scheduler. bringup and the recorder run one below.
      realtime_priority: 50           # bringup --timing realtime / --hardware: SCHED_FIFO priority of the sim or driver and the controllers (0: normal scheduler; docs/BENCHMARKS.md, "Current figures")
      # rclpy does not say which publisher sent a message: while anything but the leg's
      # force controller publishes its valve command, the sim and the driver say so (WARN on
      # /diagnostics, naming it); refuse also holds that valve safe until it has gone.
      foreign_valve_commands: report  # sim and driver, another publisher of a leg's valve command: report | refuse
    limits:
      # Commands saturate here; saturation shows in HipTorque/ForceState. The valve
      # command saturates at +-actuator.spool_max_m (force law, plant) and at
      # driver.current_min_a .. current_max_a (driver and sim, counted on /diagnostics).
      hip_torque_nm: 6.0              # |tau| limit of the trajectory controller, N m
      force_n: 120.0                  # |Fd| limit of the force controller, N (6 bar on 16 mm is ~100 N)
