# Plant simulator and sensing (SI units). What the controllers do not know.
/**:
  ros__parameters:
    sim:
      step_s: 0.0001                  # fixed integration step, well below 1 ms
      seed: 1
      knee_stop_enabled: true
    sensors:
      adc_bits: 10
      pressure_min_pa: 0.0            # sensor range mapped onto the ADC
      pressure_max_pa: 1000000.0
      pressure_noise_pa: 500.0        # 1-sigma noise before quantisation
      position_range_m: 0.10          # piston sensor range (0 .. range)
      position_noise_m: 2.0e-5
      knee_range_rad: 3.0             # knee sensor range (-range/2 .. range/2)
      knee_noise_rad: 0.001
    estimator:
      velocity_cutoff_hz: 40.0        # filter of the velocity estimates
      acceleration_cutoff_hz: 20.0
