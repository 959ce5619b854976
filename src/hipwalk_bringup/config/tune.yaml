# Gain tuning (the `tune` tool of hipwalk_sim, src/hipwalk_sim/hipwalk_sim/tools/tune.py):
# what it may change and how it judges a candidate. Not a node's parameters file:
# `tune --space FILE` takes a file of this shape instead. Loaded and checked by
# hipwalk_sim.core.tuning.load_space (a bad entry is one line, exit 2). Each
# parameter is a dotted key of the configuration (as `--set` takes it) with its
# search interval in its SI unit (parameters.schema.yaml); both ends must be values
# the schema accepts. `log: true` searches the interval on a log scale.
objective:
  # The robust objective, rad: the p-th percentile of the RMS theta1 error over the
  # plant draws (a failed draw counts as failure_rms_rad), plus saturation_penalty_rad
  # per unit of the mean share of samples at the hip torque limit beyond
  # saturation_allowed_share, plus valve_saturation_penalty_rad per unit of the mean
  # share of samples with the valve command at its stroke limit beyond
  # valve_saturation_allowed_share. Every key is needed.
  rms_percentile: 90.0
  failure_rms_rad: 1.0
  saturation_allowed_share: 0.005
  saturation_penalty_rad: 0.5
  valve_saturation_allowed_share: 0.005
  valve_saturation_penalty_rad: 0.5
space:
  paper:
    trajectory.lambda_per_s: {low: 5.0, high: 80.0, log: true}
    trajectory.boundary_layer_radps: {low: 0.1, high: 3.0, log: true}
    trajectory.eta_nm: {low: 0.1, high: 3.0, log: true}
    trajectory.model_error_fraction: {low: 0.0, high: 0.6}
    force.kv_npers: {low: 500.0, high: 10000.0, log: true}
    force.boundary_layer_n: {low: 5.0, high: 60.0, log: true}
  hybrid:
    trajectory.lambda_per_s: {low: 5.0, high: 80.0, log: true}
    trajectory.boundary_layer_radps: {low: 0.1, high: 3.0, log: true}
    trajectory.eta_nm: {low: 0.1, high: 3.0, log: true}
    trajectory.model_error_fraction: {low: 0.0, high: 0.6}
    trajectory.reach_rate_per_s: {low: 0.0, high: 60.0}
    trajectory.impact_horizon_s: {low: 0.01, high: 0.08}
    trajectory.locked_lambda_per_s: {low: 5.0, high: 80.0, log: true}
    trajectory.integral_gain_per_s2: {low: 0.0, high: 400.0}
    force.kv_npers: {low: 500.0, high: 10000.0, log: true}
    force.boundary_layer_n: {low: 5.0, high: 60.0, log: true}
