# One sample of one leg's sensors, in SI units, as the Arduino (or the
# simulator standing in for it) measured it. Published at the control rate.
std_msgs/Header header          # stamp: time of the sample; frame_id: the leg's hip frame
uint32 sequence                 # sample counter, +1 per control period (gaps show lost samples)
float64 chamber_1_pressure_pa   # cylinder chamber 1 (cap side) absolute pressure, Pa
float64 chamber_2_pressure_pa   # cylinder chamber 2 (rod side) absolute pressure, Pa
float64 piston_position_m       # piston position from its retracted end, m (gives theta1)
float64 knee_angle_rad          # knee angle theta2 relative to the upper leg, rad (flexion < 0)
