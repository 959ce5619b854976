# Output and state of the trajectory sliding-mode controller of one leg.
std_msgs/Header header          # stamp: stamp of the sensor sample this answers
uint32 sequence                 # sequence of that sensor sample
float64 hip_torque_nm           # desired hip torque tau, N m (the controller's output)
float64 theta1_desired_rad      # desired upper-leg angle theta1d, rad
float64 theta1_rad              # measured upper-leg angle theta1, rad
float64 theta1_error_rad        # theta1 - theta1d, rad
float64 dtheta1_radps           # estimated upper-leg rate, rad/s
float64 theta2_rad              # measured knee angle theta2, rad (flexion < 0; stop at 0)
float64 s_radps                 # sliding variable s = dtheta1 - dtheta1r, rad/s
float64 boundary_layer_radps    # boundary-layer thickness Phi, rad/s (|s| <= Phi: sliding)
float64 switching_gain_nm       # switching gain K, N m
bool torque_saturated           # true when hip_torque_nm was clipped to its limit
