# Pneumatic actuator, lever geometry, tubes and valve (SI units, absolute
# pressures). The paper gives none of these values; they are plausible for a
# 16 mm bore low-friction cylinder and a proportional 5/3 valve (docs/MODEL.md §5).
/**:
  ros__parameters:
    actuator:
      # Lever geometry (paper Fig 7, eq 29): lever a at constant angle gamma
      # from the vertical, cylinder from the lever tip to distance b on the leg.
      lever_length_m: 0.10            # a
      leg_attach_m: 0.15              # b
      lever_angle_rad: 1.5707963267948966   # gamma
      cylinder_retracted_m: 0.13      # cylinder length c at piston position x = 0
      stroke_m: 0.10                  # L, usable piston travel
      bore_m: 0.016                   # piston diameter -> A1
      rod_m: 0.005                    # rod diameter -> Ar, A2 = A1 - Ar
      dead_volume_1_m3: 2.0e-6        # V01, chamber 1 volume at x = 0 (incl. ports)
      dead_volume_2_m3: 2.0e-6        # V02, chamber 2 volume at x = L
      viscous_friction_nspm: 15.0     # beta
      coulomb_friction_n: 1.5         # plant only: the controller models beta alone
      # Air and supply
      supply_pressure_pa: 600000.0    # Ps, 6 bar absolute
      ambient_pressure_pa: 101325.0   # Pa
      temperature_k: 293.15           # T
      gas_constant_jpkgk: 287.0       # R
      heat_ratio: 1.4                 # k
      alpha_in: 1.4                   # heat-transfer coefficient, filling
      alpha_out: 1.0                  # heat-transfer coefficient, venting
      alpha_work: 1.2                 # heat-transfer coefficient, piston work
      discharge_coefficient: 0.8      # Cf
      critical_pressure_ratio: 0.528  # Pcr
      air_viscosity_pas: 1.81e-5      # mu
      # Tubes valve -> chamber (one per chamber, equal)
      tube_length_m: 0.3              # tube length valve -> chamber, m
      tube_inner_diameter_m: 0.0025   # tube inner diameter D, m
      # Proportional valve: current -> spool -> orifice area
      valve_max_area_m2: 2.0e-6       # orifice area at full spool travel
      spool_max_m: 0.001              # spool travel from centre to full open
      spool_overlap_m: 0.00002        # spool overlap (dead band) each side
      valve_current_center_a: 0.012   # 4..20 mA valve, 12 mA = spool centred
      valve_current_span_a: 0.008     # +-8 mA moves the spool +-spool_max_m
      spool_natural_freq_hz: 100.0    # plant only: second-order spool dynamics
      spool_damping_ratio: 0.7        # plant only: spool damping ratio
