# Command to one leg's proportional valve.
std_msgs/Header header          # stamp: stamp of the sensor sample this command answers
uint32 sequence                 # sequence of that sensor sample
float64 spool_position_m        # commanded spool position from centre, m (> 0 fills chamber 1, vents 2)
float64 valve_current_a         # the same command as valve current, A (centre = spool centred)
bool enable                     # false: the valve goes to its safe state (spool centred)
