# Plant simulator and sensing (SI units). What the controllers do not know, except
# the sensors' ranges: a sample outside them (by more than one ADC count) cannot come
# from the sensors, and the controllers answer it with the valve's safe state
# (hipwalk_control.core.safety.sample_limits). On a rig, set them to its sensors'.
/**:
  ros__parameters:
    sim:
      # Fixed RK4 step; must divide the control period and stay below the tube
      # delay (0.87 ms). Measured against 1e-5 s (closed loop, ideal sensors,
      # 4 s, nominal): 5e-4 s keeps theta1 within 1e-4 rad, pressures within
      # 0.6 kPa (< 1 ADC count), force within 0.2 N; on 40 parameter draws the
      # metrics move by < 2e-4 rad and < 0.02 N (vs 5e-5 s). 1e-3 s is not
      # enough (pressure errors ~20 kPa).
      step_s: 0.0005                  # fixed RK4 integration step (s)
      seed: 1                         # sensor-noise seed (leg i uses seed + i)
      knee_stop_enabled: true         # false removes the knee stop from the plant
      coulomb_smoothing_mps: 0.001    # Coulomb piston friction Fc tanh(x'/v): v, smooths the sign
      end_cap_restitution: 0.0        # piston on a cylinder end cap: rebound speed / impact speed (0: stops dead)
    sensors:
      adc_bits: 10                    # ADC resolution of every sensor, bits
      pressure_min_pa: 0.0            # sensor range mapped onto the ADC
      pressure_max_pa: 1000000.0      # pressure sensor range top, Pa
      pressure_noise_pa: 500.0        # 1-sigma noise before quantisation
      position_range_m: 0.10          # piston sensor range (0 .. range)
      position_noise_m: 2.0e-5        # piston sensor noise (1 sigma), m
      knee_range_rad: 3.0             # knee sensor range (-range/2 .. range/2)
      knee_noise_rad: 0.001           # knee sensor noise (1 sigma), rad
    estimator:
      # Pole frequencies of the tracking observers (hipwalk_control.core.estimator):
      # type-3/4 loops, so the gait's 0.25-1 Hz content passes without lag and
      # the cut-off only sets the noise bandwidth. 15/10 Hz: least force error
      # on the full plant at 10-bit sensing (offline_sim sweep), no tracking loss.
      velocity_cutoff_hz: 15.0        # theta1', theta2', x', Fd'
      acceleration_cutoff_hz: 10.0    # x''
