# Gaits of the paper (eqs 39-41): theta1d = -amplitude_rad * sin(omega t).
# The right leg tracks -theta1d.
/**:
  ros__parameters:
    gait:
      name: average                   # stroll | average | brisk | custom
      custom_amplitude_rad: 0.3       # amplitude of gait 'custom', rad
      custom_omega_radps: 3.141592653589793  # omega of gait 'custom', rad/s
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
