# Declared parameters of hipwalk: per field its type, unit, valid range (or
# choices) and description, written in the layout of ROS 2's
# generate_parameter_library parameter files. The values live
# in robot.yaml, actuator.yaml, gains.yaml, gaits.yaml, sim.yaml, driver.yaml
# and calibrate.yaml, one copy each: every key there has exactly one entry
# here, and every entry a key (hipwalk_control/core/config.py refuses the
# configuration otherwise; the sections driver and calibrate are checked by
# hipwalk_driver/core/calibration.py and hipwalk_driver/core/rig_calibration.py).
# The runtime parameters of a process (section runtime) have no YAML file:
# their defaults are the entries' default_value (hipwalk_control/ros/runtime.py).
#
# From this file come the validation of every value
# (hipwalk_control/core/param_schema.py), the ROS parameter descriptors of the
# nodes (hipwalk_control/ros/ros_params.py) and docs/parameters.md
# (`python -m hipwalk_control.tools.parameters_doc`, console script
# `parameters_doc`).
#
# type: double | int | bool | string | int_array. unit: SI; "1" is dimensionless.
# validation, checked in the order written (a comparison also needs a finite number):
#   gt<>: [b]  value > b          gt_eq<>: [b]  value >= b
#   lt<>: [b]  value < b          lt_eq<>: [b]  value <= b
#   bounds<>: [lo, hi]  lo <= value <= hi (an integer, for type int)
#   open_bounds<>: [lo, hi]  lo < value < hi
#   finite<>: null  any finite number
#   one_of<>: [[a, b]]  one of the listed words; `refused_as` names the field in
#   the error ("unknown leg model 'x', expected one of ...").
#   not_empty<>: null  a non-empty string
#   unique<>: null  an array of distinct values
#   lower_element_bounds<>: [b]  an array whose every value is >= b
# default_value: the default of a parameter that no YAML file holds.
# Relations between fields (rod_m < bore_m, ...) are checked by the dataclasses
# of hipwalk_control/core/params.py and named in the descriptions here.
robot:
  gravity_mps2: {
    type: double,
    unit: "m/s^2",
    description: "g, gravitational acceleration",
    validation: {gt<>: [0]},
  }
  upper_length_m: {
    type: double,
    unit: "m",
    description: "l1, hip to knee",
    validation: {gt<>: [0]},
  }
  upper_mass_kg: {
    type: double,
    unit: "kg",
    description: "m1, upper-leg mass",
    validation: {gt<>: [0]},
  }
  upper_com_m: {
    type: double,
    unit: "m",
    description: "lc1, hip to upper-leg centre of mass",
    validation: {gt<>: [0]},
  }
  upper_inertia_kgm2: {
    type: double,
    unit: "kg m^2",
    description: "I1, about the upper-leg centre of mass",
    validation: {gt<>: [0]},
  }
  lower_length_m: {
    type: double,
    unit: "m",
    description: "l2, knee to foot",
    validation: {gt<>: [0]},
  }
  lower_mass_kg: {
    type: double,
    unit: "kg",
    description: "m2, lower-leg mass",
    validation: {gt<>: [0]},
  }
  lower_com_m: {
    type: double,
    unit: "m",
    description: "lc2, knee to lower-leg centre of mass",
    validation: {gt<>: [0]},
  }
  lower_inertia_kgm2: {
    type: double,
    unit: "kg m^2",
    description: "I2, about the lower-leg centre of mass",
    validation: {gt<>: [0]},
  }
  knee_stop_angle_rad: {
    type: double,
    unit: "rad",
    description: "knee stop: largest theta2 (straight leg), rad",
    validation: {finite<>: null},
  }
  knee_stop_stiffness_nm_per_rad: {
    type: double,
    unit: "N m/rad",
    description: "knee stop stiffness while penetrating, N m/rad",
    validation: {gt_eq<>: [0]},
  }
  knee_stop_damping_nms_per_rad: {
    type: double,
    unit: "N m s/rad",
    description: "knee stop damping while penetrating, N m s/rad",
    validation: {gt_eq<>: [0]},
  }
actuator:
  lever_length_m: {
    type: double,
    unit: "m",
    description: "a, lever length (paper Fig 7, eq 29)",
    validation: {gt<>: [0]},
  }
  leg_attach_m: {
    type: double,
    unit: "m",
    description: "b, distance along the leg from the hip to the cylinder attachment",
    validation: {gt<>: [0]},
  }
  lever_angle_rad: {
    type: double,
    unit: "rad",
    description: "gamma, constant lever angle from the vertical",
    validation: {finite<>: null},
  }
  cylinder_retracted_m: {
    type: double,
    unit: "m",
    description: "cylinder length c at piston position x = 0",
    validation: {gt<>: [0]},
  }
  stroke_m: {
    type: double,
    unit: "m",
    description: "L, usable piston travel",
    validation: {gt<>: [0]},
  }
  bore_m: {
    type: double,
    unit: "m",
    description: "piston diameter -> A1",
    validation: {gt<>: [0]},
  }
  rod_m: {
    type: double,
    unit: "m",
    description: "rod diameter -> Ar, A2 = A1 - Ar; must be smaller than bore_m",
    validation: {gt<>: [0]},
  }
  dead_volume_1_m3: {
    type: double,
    unit: "m^3",
    description: "V01, chamber 1 volume at x = 0 (incl. ports)",
    validation: {gt<>: [0]},
  }
  dead_volume_2_m3: {
    type: double,
    unit: "m^3",
    description: "V02, chamber 2 volume at x = L",
    validation: {gt<>: [0]},
  }
  viscous_friction_nspm: {
    type: double,
    unit: "N s/m",
    description: "beta, viscous piston friction",
    validation: {gt_eq<>: [0]},
  }
  coulomb_friction_n: {
    type: double,
    unit: "N",
    description: "Coulomb piston friction Fc (plant only: the controller models beta alone)",
    validation: {gt_eq<>: [0]},
  }
  supply_pressure_pa: {
    type: double,
    unit: "Pa, ambient pressure (absolute)",
    description: "Ps, supply pressure (absolute; 6 bar); must exceed ambient_pressure_pa",
    validation: {gt<>: [0]},
  }
  ambient_pressure_pa: {
    type: double,
    unit: "Pa, ambient pressure (absolute)",
    description: "Pa, ambient pressure (absolute)",
    validation: {gt<>: [0]},
  }
  temperature_k: {
    type: double,
    unit: "K",
    description: "T, air temperature",
    validation: {gt<>: [0]},
  }
  gas_constant_jpkgk: {
    type: double,
    unit: "J/(kg K)",
    description: "R, specific gas constant of air",
    validation: {gt<>: [0]},
  }
  heat_ratio: {
    type: double,
    unit: "1",
    description: "k, heat capacity ratio of air",
    validation: {gt<>: [1]},
  }
  alpha_in: {
    type: double,
    unit: "1",
    description: "heat-transfer coefficient, filling",
    validation: {gt<>: [0]},
  }
  alpha_out: {
    type: double,
    unit: "1",
    description: "heat-transfer coefficient, venting",
    validation: {gt<>: [0]},
  }
  alpha_work: {
    type: double,
    unit: "1",
    description: "heat-transfer coefficient, piston work",
    validation: {gt<>: [0]},
  }
  discharge_coefficient: {
    type: double,
    unit: "1",
    description: "Cf, discharge coefficient of the valve orifice",
    validation: {gt<>: [0]},
  }
  critical_pressure_ratio: {
    type: double,
    unit: "1",
    description: "Pcr, critical pressure ratio of the orifice flow",
    validation: {gt<>: [0], lt<>: [1]},
  }
  air_viscosity_pas: {
    type: double,
    unit: "Pa s",
    description: "mu, dynamic viscosity of air",
    validation: {gt<>: [0]},
  }
  tube_length_m: {
    type: double,
    unit: "m",
    description: "tube length valve -> chamber, m",
    validation: {gt_eq<>: [0]},
  }
  tube_inner_diameter_m: {
    type: double,
    unit: "m",
    description: "tube inner diameter D, m",
    validation: {gt<>: [0]},
  }
  valve_max_area_m2: {
    type: double,
    unit: "m^2",
    description: "orifice area at full spool travel",
    validation: {gt<>: [0]},
  }
  spool_max_m: {
    type: double,
    unit: "m",
    description: "spool travel from centre to full open",
    validation: {gt<>: [0]},
  }
  spool_overlap_m: {
    type: double,
    unit: "m",
    description: "spool overlap (dead band) each side; must be smaller than spool_max_m",
    validation: {gt_eq<>: [0]},
  }
  valve_current_center_a: {
    type: double,
    unit: "A",
    description: "4..20 mA valve, 12 mA = spool centred",
    validation: {gt_eq<>: [0]},
  }
  valve_current_span_a: {
    type: double,
    unit: "A",
    description: "+-8 mA moves the spool +-spool_max_m",
    validation: {gt<>: [0]},
  }
  spool_natural_freq_hz: {
    type: double,
    unit: "Hz",
    description: "natural frequency of the second-order spool dynamics (plant only)",
    validation: {gt<>: [0]},
  }
  spool_damping_ratio: {
    type: double,
    unit: "1",
    description: "plant only: spool damping ratio",
    validation: {gt<>: [0]},
  }
trajectory:
  lambda_per_s: {
    type: double,
    unit: "1/s",
    description: "lambda <= rate/5 (Slotine & Li)",
    validation: {gt<>: [0]},
  }
  boundary_layer_radps: {
    type: double,
    unit: "rad/s",
    description: "Phi, |e| <= Phi/lambda inside the layer",
    validation: {gt<>: [0]},
  }
  eta_nm: {
    type: double,
    unit: "N m",
    description: "eta > 0, sliding condition margin (tuned on the full plant, offline_sim)",
    validation: {gt<>: [0]},
  }
  model_error_fraction: {
    type: double,
    unit: "1",
    description: "K = fraction * |M th1r'' + C th1r' + G| + eta (eq 23)",
    validation: {gt_eq<>: [0]},
  }
  mass_factor: {
    type: double,
    unit: "1",
    description: "Mhat = mass_factor * Mtilde (eq 26)",
    validation: {gt<>: [0]},
  }
  coriolis_factor: {
    type: double,
    unit: "1",
    description: "Chat = coriolis_factor * Ctilde (eq 27)",
    validation: {gt_eq<>: [0]},
  }
  gravity_factor: {
    type: double,
    unit: "1",
    description: "Ghat = gravity_factor * Gtilde (eq 28)",
    validation: {gt_eq<>: [0]},
  }
  leg_model: {
    type: string,
    description: "controller's leg model",
    refused_as: "leg model",
    validation: {one_of<>: [[physical, paper]]},
  }
  controller: {
    type: string,
    description: "trajectory law: the paper's SMC (eqs 19-28) or the knee-stop-aware hybrid (hipwalk_control/core/hybrid_smc.py)",
    refused_as: "trajectory controller",
    validation: {one_of<>: [[paper, hybrid]]},
  }
  knee_lock_enter_rad: {
    type: double,
    unit: "rad",
    description: "hybrid: knee on its stop once theta2 >= L - this (L: the knee's measured extension limit), rad",
    validation: {gt_eq<>: [0]},
  }
  knee_lock_exit_rad: {
    type: double,
    unit: "rad",
    description: "hybrid: knee off its stop once theta2 < L - this, rad; must exceed knee_lock_enter_rad (hysteresis)",
    validation: {gt<>: [0]},
  }
  knee_lock_rate_radps: {
    type: double,
    unit: "rad/s",
    description: "hybrid: not on the stop while flexing faster than this, rad/s",
    validation: {gt_eq<>: [0]},
  }
  knee_limit_rise_radps: {
    type: double,
    unit: "rad/s",
    description: "hybrid: the knee's measured extension limit L follows a knee beyond it at most this fast, rad/s",
    validation: {gt<>: [0]},
  }
  knee_limit_decay_radps: {
    type: double,
    unit: "rad/s",
    description: "hybrid: L relaxes towards a knee below it this fast, rad/s",
    validation: {gt_eq<>: [0]},
  }
  knee_stop_absent_rad: {
    type: double,
    unit: "rad",
    description: "hybrid: L this far beyond robot.knee_stop_angle_rad means no stop (the paper's law), rad",
    validation: {gt<>: [0]},
  }
  knee_arrive_radps: {
    type: double,
    unit: "rad/s",
    description: "hybrid: a knee extending faster than this arrives at L, rad/s",
    validation: {gt_eq<>: [0]},
  }
  knee_rest_radps: {
    type: double,
    unit: "rad/s",
    description: "hybrid: an arrived knee slower than this within knee_lock_enter_rad of L rests there, rad/s",
    validation: {gt<>: [0]},
  }
  knee_rest_s: {
    type: double,
    unit: "s",
    description: "hybrid: resting this long confirms the stop; until then the law is the paper's, s",
    validation: {gt_eq<>: [0]},
  }
  impact_horizon_s: {
    type: double,
    unit: "s",
    description: "hybrid: knee impact predicted within this: track the hip momentum, s",
    validation: {gt_eq<>: [0]},
  }
  locked_lambda_per_s: {
    type: double,
    unit: "1/s",
    description: "hybrid: lambda of the momentum form (knee on its stop or about to hit it), 1/s",
    validation: {gt<>: [0]},
  }
  reach_rate_per_s: {
    type: double,
    unit: "1/s",
    description: "hybrid: extra reaching rate for |s| beyond the layer, 1/s (0: none)",
    validation: {gt_eq<>: [0]},
  }
  integral_gain_per_s2: {
    type: double,
    unit: "1/s^2",
    description: "hybrid: integral action inside the layer, one torque bias per knee state, 1/s^2 (0: none)",
    validation: {gt_eq<>: [0]},
  }
force:
  kv_npers: {
    type: double,
    unit: "N/s",
    description: "Kv, sliding gain on ds/dt (reaching rate)",
    validation: {gt<>: [0]},
  }
  boundary_layer_n: {
    type: double,
    unit: "N",
    description: "Phi, boundary layer of the force sliding surface",
    validation: {gt<>: [0]},
  }
control:
  rate_hz: {
    type: double,
    unit: "Hz",
    description: "control rate, Hz (one sensor sample and one command per period)",
    validation: {gt<>: [0]},
  }
  sensor_timeout_s: {
    type: double,
    unit: "s",
    description: "controllers: no fresh sensor sample for this long is sensor loss (stop commanding), s",
    validation: {gt<>: [0]},
  }
  realtime_priority: {
    type: int,
    unit: "1",
    description: "bringup --timing realtime / --hardware: SCHED_FIFO priority of the sim or driver and the controllers (0: normal scheduler; docs/BENCHMARKS.md, 'Current figures')",
    validation: {bounds<>: [0, 99]},
  }
  foreign_valve_commands: {
    type: string,
    description: "what the sim and the driver do while another publisher writes a leg's valve command: report it (WARN on /diagnostics) or refuse every command (valve safe)",
    validation: {one_of<>: [[report, refuse]]},
  }
limits:
  hip_torque_nm: {
    type: double,
    unit: "N m",
    description: "|tau| limit of the trajectory controller, N m",
    validation: {gt<>: [0]},
  }
  force_n: {
    type: double,
    unit: "N",
    description: "|Fd| limit of the force controller, N (6 bar on 16 mm is ~100 N)",
    validation: {gt<>: [0]},
  }
sim:
  step_s: {
    type: double,
    unit: "s",
    description: "fixed RK4 integration step (s)",
    validation: {gt<>: [0]},
  }
  seed: {
    type: int,
    unit: "1",
    description: "sensor-noise seed (leg i uses seed + i)",
  }
  knee_stop_enabled: {
    type: bool,
    description: "false removes the knee stop from the plant",
  }
  coulomb_smoothing_mps: {
    type: double,
    unit: "m/s",
    description: "Coulomb piston friction Fc tanh(x'/v): v, smooths the sign",
    validation: {gt<>: [0]},
  }
  end_cap_restitution: {
    type: double,
    unit: "1",
    description: "piston on a cylinder end cap: rebound speed / impact speed (0: stops dead)",
    validation: {bounds<>: [0, 1]},
  }
sensors:
  adc_bits: {
    type: int,
    unit: "bit",
    description: "ADC resolution of every sensor",
    validation: {bounds<>: [1, 24]},
  }
  pressure_min_pa: {
    type: double,
    unit: "Pa, ambient pressure (absolute)",
    description: "pressure sensor range bottom (mapped onto ADC count 0), Pa",
  }
  pressure_max_pa: {
    type: double,
    unit: "Pa, ambient pressure (absolute)",
    description: "pressure sensor range top, Pa; must exceed pressure_min_pa",
  }
  pressure_noise_pa: {
    type: double,
    unit: "Pa, ambient pressure (absolute)",
    description: "pressure sensor noise (1 sigma, before quantisation), Pa",
    validation: {gt_eq<>: [0]},
  }
  position_range_m: {
    type: double,
    unit: "m",
    description: "piston sensor range (0 .. range)",
    validation: {gt<>: [0]},
  }
  position_noise_m: {
    type: double,
    unit: "m",
    description: "piston sensor noise (1 sigma), m",
    validation: {gt_eq<>: [0]},
  }
  knee_range_rad: {
    type: double,
    unit: "rad",
    description: "knee sensor range (-range/2 .. range/2)",
    validation: {gt<>: [0]},
  }
  knee_noise_rad: {
    type: double,
    unit: "rad",
    description: "knee sensor noise (1 sigma), rad",
    validation: {gt_eq<>: [0]},
  }
estimator:
  velocity_cutoff_hz: {
    type: double,
    unit: "Hz",
    description: "pole frequency of the velocity observers (theta1', theta2', x', Fd')",
    validation: {gt<>: [0]},
  }
  acceleration_cutoff_hz: {
    type: double,
    unit: "Hz",
    description: "pole frequency of the piston acceleration observer (x'')",
    validation: {gt<>: [0]},
  }
gait:
  name: {
    type: string,
    description: "the selected gait",
    refused_as: "gait",
    validation: {one_of<>: [[stroll, average, brisk, custom, passive]]},
  }
  custom_amplitude_rad: {
    type: double,
    unit: "rad",
    description: "amplitude of gait 'custom', rad",
    validation: {gt_eq<>: [0]},
  }
  custom_omega_radps: {
    type: double,
    unit: "rad/s",
    description: "omega of gait 'custom', rad/s",
    validation: {gt<>: [0]},
  }
  ramp_s: {
    type: double,
    unit: "s",
    description: "amplitude ramps from 0 over this long at the start and on a stop, s (0: none; bringup --hardware: 5)",
    validation: {gt_eq<>: [0], lt_eq<>: [30]},
  }
gaits:
  # Every named gait of gaits.yaml (stroll, average, brisk): the same fields.
  __each_gait:
    amplitude_rad: {
      type: double,
      unit: "rad",
      description: "theta1d amplitude, rad",
      validation: {gt_eq<>: [0]},
    }
    omega_radps: {
      type: double,
      unit: "rad/s",
      description: "theta1d angular frequency, rad/s",
      validation: {gt<>: [0]},
    }
  # The compass-gait limit cycle of the 'passive' gait (hipwalk_control/core/passive_gait.py).
  passive:
    slope_rad: {
      type: double,
      unit: "rad",
      description: "slope of the passive walker's ramp, rad",
      validation: {open_bounds<>: [0, 0.3]},
    }
    hip_mass_kg: {
      type: double,
      unit: "kg",
      description: "point mass at the walker's hip, kg (Table 1 has none)",
      validation: {gt_eq<>: [0]},
    }
    harmonics: {
      type: int,
      unit: "1",
      description: "Fourier harmonics of the fitted reference",
      validation: {bounds<>: [1, 40]},
    }
# The Arduino driver (driver.yaml; hipwalk_driver/core/calibration.py builds
# DriverConfig; docs/PROTOCOL.md). Relations checked there: reconnect_max_s >=
# reconnect_initial_s, current_max_a > current_min_a, both current limits
# inside the DAC's range through each leg's valve calibration, a calibration
# gain other than 0, firmware_build_id 16 hex digits or "".
driver:
  port: {
    type: string,
    description: "serial device; a udev symlink (/dev/serial/by-id/...) survives replugging",
    validation: {not_empty<>: null},
  }
  baud: {
    type: int,
    unit: "bit/s",
    description: "serial baud rate, 8N1; 1 kHz frames of 2 legs need 400 kbit/s (at most 75 % of it used), 115200 cannot carry them",
    validation: {gt<>: [0]},
  }
  watchdog_ms: {
    type: int,
    unit: "ms",
    description: "a leg's valve goes to its safe state after this long without a valid command (the Arduino refuses a longer watchdog: hipwalk_driver/core/codec.py WATCHDOG_CEILING_MS)",
    validation: {gt<>: [0], lt_eq<>: [50]},
  }
  stall_timeout_ms: {
    type: double,
    unit: "ms",
    description: "port open but no valid sensor frame for this long: stream stalled (ERROR)",
    validation: {gt<>: [0]},
  }
  late_frame_ms: {
    type: double,
    unit: "ms",
    description: "a frame received this much later than the least delay seen counts as late",
    validation: {gt<>: [0]},
  }
  late_warn_fraction: {
    type: double,
    unit: "1",
    description: "WARN when more than this share of a diagnostics window's frames were late",
    validation: {bounds<>: [0, 1]},
  }
  reconnect_initial_s: {
    type: double,
    unit: "s",
    description: "first retry delay after the port was lost or failed to open",
    validation: {gt<>: [0]},
  }
  reconnect_max_s: {
    type: double,
    unit: "s",
    description: "the retry delay doubles per failure up to this (>= reconnect_initial_s)",
    validation: {finite<>: null},
  }
  diagnostics_period_s: {
    type: double,
    unit: "s",
    description: "/diagnostics period; the WARN counters count over this window",
    validation: {gt<>: [0]},
  }
  adc_bits: {
    type: int,
    unit: "1",
    description: "Arduino ADC resolution: sensor counts 0 .. 2^adc_bits - 1 (u16 on the wire)",
    validation: {bounds<>: [1, 16]},
  }
  dac_bits: {
    type: int,
    unit: "1",
    description: "valve DAC resolution (MCP4922: 12): set-points 0 .. 2^dac_bits - 1 (u16 on the wire)",
    validation: {bounds<>: [1, 16]},
  }
  current_min_a: {
    type: double,
    unit: "A",
    description: "lowest valve current sent; a command below is clamped (and logged), NaN or infinity sends the leg to its safe state",
    validation: {finite<>: null},
  }
  current_max_a: {
    type: double,
    unit: "A",
    description: "highest valve current sent (> current_min_a); a command above is clamped (and logged)",
    validation: {finite<>: null},
  }
  identity_timeout_ms: {
    type: double,
    unit: "ms",
    description: "port open but no identity frame from the firmware for this long: refused (ERROR)",
    validation: {gt<>: [0]},
  }
  firmware_build_id: {
    type: string,
    description: "16 hex digits: refuse any other build (flash prints it); \"\": any build of this protocol version",
  }
  # Per leg slot of the Arduino (leg0: the first entry of driver_node's `legs`,
  # inputs A0-A3, DAC channel A; leg1: the second, A4-A7, DAC channel B).
  # Sensors: value = offset + gain * counts; valve: counts = offset + gain * current.
  calibration:
    __each_leg:
      chamber_1_pressure:
        offset_pa: {
          type: double,
          unit: "Pa",
          description: "chamber 1 absolute pressure at 0 counts",
          validation: {finite<>: null},
        }
        gain_pa_per_count: {
          type: double,
          unit: "Pa",
          description: "chamber 1 pressure per ADC count (not 0)",
          validation: {finite<>: null},
        }
      chamber_2_pressure:
        offset_pa: {
          type: double,
          unit: "Pa",
          description: "chamber 2 absolute pressure at 0 counts",
          validation: {finite<>: null},
        }
        gain_pa_per_count: {
          type: double,
          unit: "Pa",
          description: "chamber 2 pressure per ADC count (not 0)",
          validation: {finite<>: null},
        }
      piston_position:
        offset_m: {
          type: double,
          unit: "m",
          description: "piston position at 0 counts, from retracted",
          validation: {finite<>: null},
        }
        gain_m_per_count: {
          type: double,
          unit: "m",
          description: "piston position per ADC count (not 0)",
          validation: {finite<>: null},
        }
      knee_angle:
        offset_rad: {
          type: double,
          unit: "rad",
          description: "knee angle at 0 counts (flexion < 0)",
          validation: {finite<>: null},
        }
        gain_rad_per_count: {
          type: double,
          unit: "rad",
          description: "knee angle per ADC count (not 0)",
          validation: {finite<>: null},
        }
      valve:
        offset_counts: {
          type: double,
          unit: "1",
          description: "DAC counts at 0 A",
          validation: {finite<>: null},
        }
        gain_counts_per_a: {
          type: double,
          unit: "1/A",
          description: "DAC counts per ampere of valve current (not 0)",
          validation: {finite<>: null},
        }
# The guided rig calibration (calibrate.yaml; hipwalk_driver/tools/calibrate.py,
# hipwalk_driver/core/rig_calibration.py). Times count Arduino samples
# (control.rate_hz), except first_frame_timeout_s.
calibrate:
  first_frame_timeout_s: {
    type: double,
    unit: "s",
    description: "no valid sensor frame from the port within this (wall clock): refused",
    validation: {gt<>: [0]},
  }
  settle_s: {
    type: double,
    unit: "s",
    description: "after each step's Enter, samples discarded while the rig settles",
    validation: {gt_eq<>: [0]},
  }
  average_s: {
    type: double,
    unit: "s",
    description: "samples averaged per step (mean and 1-sigma noise reported)",
    validation: {gt<>: [0]},
  }
  min_span_counts: {
    type: double,
    unit: "1",
    description: "two calibration points closer than this (ADC counts): refused",
    validation: {gt<>: [0]},
  }
  max_noise_fraction: {
    type: double,
    unit: "1",
    description: "a point's noise (1 sigma) above this share of the span: refused",
    validation: {gt<>: [0]},
  }
  valve_search_a: {
    type: double,
    unit: "A",
    description: "half-width of the valve-centre search around actuator.valve_current_center_a",
    validation: {gt<>: [0]},
  }
  valve_coarse_step_a: {
    type: double,
    unit: "A",
    description: "coarse step of the valve-centre search (the fine step is one DAC count)",
    validation: {gt<>: [0]},
  }
  valve_precondition_s: {
    type: double,
    unit: "s",
    description: "held at one end of the search first: the chambers filled one way",
    validation: {gt<>: [0]},
  }
  valve_settle_s: {
    type: double,
    unit: "s",
    description: "after each step of the command, before measuring (spool settling)",
    validation: {gt_eq<>: [0]},
  }
  valve_coarse_window_s: {
    type: double,
    unit: "s",
    description: "measuring window of a coarse probe",
    validation: {gt<>: [0]},
  }
  valve_fine_window_s: {
    type: double,
    unit: "s",
    description: "measuring window of a fine probe",
    validation: {gt<>: [0]},
  }
  valve_edge_samples: {
    type: int,
    unit: "1",
    description: "samples averaged at each end of a window to see the pressures move",
    validation: {gt_eq<>: [1]},
  }
  valve_flow_counts: {
    type: double,
    unit: "1",
    description: "a chamber pressure moving this many ADC counts in a window: flow",
    validation: {gt<>: [0]},
  }
  valve_retries: {
    type: int,
    unit: "1",
    description: "valve made safe by the Arduino during a search: searched again up to this often",
    validation: {gt_eq<>: [1]},
  }
# The rig check's pass/fail limits (rig_check.yaml; hipwalk_driver/tools/rig_check.py,
# hipwalk_driver/core/rig_check.py). Times are on the Arduino's clock (the frames'
# t_us) unless the description says wall clock.
rig_check:
  connect_timeout_s: {
    type: double,
    unit: "s",
    description: "wall clock: the first configured frame within this (a USB Arduino resets when the port opens, ~2 s)",
    validation: {gt<>: [0]},
  }
  frame_timeout_s: {
    type: double,
    unit: "s",
    description: "wall clock: no frame for this long ends the check (stream lost)",
    validation: {gt<>: [0]},
  }
  rest_frames: {
    type: int,
    unit: "1",
    description: "frames at rest, valves safe, for the sensor and stream lines",
    validation: {gt_eq<>: [10]},
  }
  sensor_noise_max_counts: {
    type: double,
    unit: "1",
    description: "a sensor at rest: standard deviation at most this, ADC counts",
    validation: {gt<>: [0]},
  }
  rate_tolerance: {
    type: double,
    unit: "1",
    description: "the Arduino's sample rate within this fraction of control.rate_hz",
    validation: {gt<>: [0]},
  }
  jitter_max_us: {
    type: double,
    unit: "us",
    description: "every sample instant within this of the mean period's grid",
    validation: {gt<>: [0]},
  }
  frames_lost_max_fraction: {
    type: double,
    unit: "1",
    description: "frames lost (sequence gaps) or flagged OVERRUN: at most this share",
    validation: {gt<>: [0]},
  }
  enable_frames: {
    type: int,
    unit: "1",
    description: "frames of centred (no flow) commands that enable the valves before the watchdog and e-stop tests",
    validation: {gt<>: [0]},
  }
  watchdog_wait_ms: {
    type: double,
    unit: "ms",
    description: "the watchdog test waits this long for the safe state",
    validation: {gt<>: [0]},
  }
  watchdog_slack_ms: {
    type: double,
    unit: "ms",
    description: "the watchdog bound beyond watchdog_ms + one period: the firmware checks after the sample's ADC conversion and frame (docs/PROTOCOL.md 'Failsafe': (50, 51.5] ms on the chip)",
    validation: {gt<>: [0]},
  }
  estop_safe_max_ms: {
    type: double,
    unit: "ms",
    description: "the e-stop (enable bits cleared) and the reset show within this",
    validation: {gt<>: [0]},
  }
  estop_hold_frames: {
    type: int,
    unit: "1",
    description: "frames of stale set-points (enable bit set, fresh bit clear) a stopped leg must ignore",
    validation: {gt<>: [0]},
  }
  valve_step_a: {
    type: double,
    unit: "A",
    description: "the direction test's valve current off the centre (actuator.valve_current_center_a)",
    validation: {gt<>: [0]},
  }
  valve_time_max_s: {
    type: double,
    unit: "s",
    description: "longest a direction test drives the valve",
    validation: {gt<>: [0]},
  }
  valve_travel_m: {
    type: double,
    unit: "m",
    description: "a direction test stops once the piston moved this far",
    validation: {gt<>: [0]},
  }
  valve_end_margin_m: {
    type: double,
    unit: "m",
    description: "... or came this close to an end of the stroke",
    validation: {gt<>: [0]},
  }
  valve_min_travel_m: {
    type: double,
    unit: "m",
    description: "a direction passes if the piston moved the expected way by more than this, m ...",
    validation: {gt<>: [0]},
  }
  valve_noise_factor: {
    type: double,
    unit: "1",
    description: "... and by more than this many times the piston's noise at rest",
    validation: {gt<>: [0]},
  }
  settle_frames: {
    type: int,
    unit: "1",
    description: "frames with the valves safe after each direction test",
    validation: {gt<>: [0]},
  }
# The parameters of one node, not of a configuration file (hipwalk_control/ros/node_parameters.py):
# declared by that node alone under their plain name (`sim_node --ros-args -p
# duration_s:=5`), read once at start-up, default the schema's default_value. bringup
# sets them for its children from its own options.
nodes:
  sim_node:
    legs: {
      type: string_array,
      description: "leg namespaces: [''] for one leg, ['left', 'right'] for two (distinct names)",
      default_value: [""],
    }
    timing_mode: {
      type: string,
      description: "lockstep (each sample waits for the command answering the previous one) or realtime (one sample per period of the wall clock)",
      validation: {one_of<>: [[lockstep, realtime]]},
      default_value: lockstep,
    }
    lockstep_timeout_s: {
      type: double,
      unit: "s",
      description: "lockstep: the sample is sent again after this long (wall clock) without a command",
      validation: {gt<>: [0]},
      default_value: 2.0,
    }
    duration_s: {
      type: double,
      unit: "s",
      description: "stop after this much simulated time (0: run on)",
      validation: {gt_eq<>: [0]},
      default_value: 0.0,
    }
    min_sensor_subscribers: {
      type: int,
      unit: "1",
      description: "start once every leg's hip/sensors has this many subscribers",
      validation: {gt_eq<>: [0]},
      default_value: 1,
    }
    joint_state_divider: {
      type: int,
      unit: "1",
      description: "publish joint_states every N samples",
      validation: {gt_eq<>: [1]},
      default_value: 1,
    }
    stats_file: {
      type: string,
      description: "write the loop's timing statistics (JSON) to this file at the end (empty: none)",
      default_value: "",
    }
    events_file: {
      type: string,
      description: "write every valve transition (JSON lines) to this file (empty: none)",
      default_value: "",
    }
    missed_file: {
      type: string,
      description: "realtime: write every missed deadline (JSON: per leg sequence, published, next published and answered times, monotonic s) to this file at the end (empty: none)",
      default_value: "",
    }
  driver_node:
    legs: {
      type: string_array,
      description: "leg namespaces: [''] for one leg, ['left', 'right'] for two; leg i is the Arduino's slot i",
      default_value: [""],
    }
    autostart: {
      type: bool,
      description: "configure and activate at start (false: wait for a lifecycle manager)",
      default_value: true,
    }
    duration_s: {
      type: double,
      unit: "s",
      description: "stop after this much Arduino time of published samples (0: run on)",
      validation: {gt_eq<>: [0]},
      default_value: 0.0,
    }
    joint_state_divider: {
      type: int,
      unit: "1",
      description: "publish joint_states every N samples",
      validation: {gt_eq<>: [1]},
      default_value: 1,
    }
  trajectory_node:
    mirror_gait: {
      type: bool,
      description: "track -theta1d (the second leg of a two-leg walk, in antiphase)",
      default_value: false,
    }
# How a node's process runs (hipwalk_control/ros/runtime.py): read-only ROS
# parameters of every node, read once at start-up; bringup sets them from
# --executor, --rt-priority, --cpu-pinning. No YAML file holds them.
runtime:
  executor: {
    type: string,
    description: "executor the process spins its nodes in: single or events (rclpy's SingleThreadedExecutor or its C++ EventsExecutor; bringup: --executor)",
    validation: {one_of<>: [[single, events]]},
    default_value: single,
  }
  realtime_priority: {
    type: int,
    unit: "1",
    description: "SCHED_FIFO priority of every thread of the process (0: the normal scheduler; bringup: --rt-priority)",
    validation: {bounds<>: [0, 99]},
    default_value: 0,
  }
  cpus: {
    type: int_array,
    unit: "1",
    description: "CPU numbers every thread of the process runs on, e.g. [1] or [0, 2] (empty: every CPU; bringup: --cpu-pinning)",
    validation: {unique<>: null, lower_element_bounds<>: [0]},
    default_value: [],
  }
