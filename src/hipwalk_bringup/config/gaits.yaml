# Gaits of the paper (eqs 39-41): theta1d = -amplitude_rad * sin(omega t).
# The right leg tracks -theta1d (for 'passive': the same curve half a stride later).
/**:
  ros__parameters:
    gait:
      name: average                   # stroll | average | brisk | custom | passive
      custom_amplitude_rad: 0.3       # amplitude of gait 'custom', rad
      custom_omega_radps: 3.141592653589793  # omega of gait 'custom', rad/s
      ramp_s: 0.0                     # amplitude ramps from 0 over this long at the start and on a stop, s (0: none; bringup --hardware: 5)
    gaits:
      stroll:
        amplitude_rad: 0.3            # theta1d amplitude, rad
        omega_radps: 1.5707963267948966  # theta1d angular frequency, rad/s
      average:
        amplitude_rad: 0.3            # theta1d amplitude, rad
        omega_radps: 3.141592653589793  # theta1d angular frequency, rad/s
      brisk:
        amplitude_rad: 0.3            # theta1d amplitude, rad
        omega_radps: 6.283185307179586  # theta1d angular frequency, rad/s
      # The hip trajectory of a passive compass-gait walker made of two of these
      # legs (knee on its stop) walking down a slope: the limit cycle of its
      # step-to-step map (hipwalk_control.core.passive_gait), as a Fourier series.
      passive:
        slope_rad: 0.02               # slope of the passive walker's ramp, rad
        hip_mass_kg: 0.0              # point mass at the walker's hip, kg (Table 1 has none)
        harmonics: 10                 # Fourier harmonics of the fitted reference
