# Controller gains (SI units).
/**:
  ros__parameters:
    trajectory:
      # s = dtheta1 - dtheta1r, dtheta1r = dtheta1d - lambda (theta1 - theta1d)
      lambda_per_s: 20.0              # lambda <= rate/5 (Slotine & Li)
      boundary_layer_radps: 0.5       # Phi, |e| <= Phi/lambda inside the layer
      eta_nm: 0.2                     # eta > 0, sliding condition margin
      model_error_fraction: 0.2       # K = fraction * |M th1r'' + C th1r' + G| + eta (eq 23)
      # Model error of the controller's model (eqs 26-28): Mhat = 0.9 M etc.
      mass_factor: 0.9
      coriolis_factor: 0.8
      gravity_factor: 0.9
      leg_model: physical             # controller's leg model: physical | paper
    force:
      # s = P1 A1 - P2 A2 - Pa Ar - beta x' - Fd (eq 30)
      kv_npers: 3000.0                # Kv, sliding gain on ds/dt
      boundary_layer_n: 2.0           # Phi
    control:
      rate_hz: 1000.0
