# State of the force sliding-mode controller of one leg. Force tracking works
# when force_error_n stays small and in_boundary_layer is true.
std_msgs/Header header          # stamp: stamp of the sensor sample this answers
uint32 sequence                 # sequence of that sensor sample
float64 force_desired_n         # desired cylinder force Fd from the hip torque (eq 29), N
float64 force_measured_n        # measured force P1 A1 - P2 A2 - Pa Ar, N
float64 force_error_n           # force_measured_n - force_desired_n, N
float64 s_n                     # sliding variable s = P1A1 - P2A2 - PaAr - beta dx - Fd, N
float64 boundary_layer_n        # boundary-layer thickness Phi, N
bool in_boundary_layer          # |s| <= Phi
bool force_saturated            # true when force_desired_n was clipped to its limit
bool valve_saturated            # true when the spool command is at its stroke limit (+-actuator.spool_max_m): the law asks for more flow than the valve gives
float64 chamber_1_pressure_pa   # P1 used for this step, Pa
float64 chamber_2_pressure_pa   # P2 used for this step, Pa
