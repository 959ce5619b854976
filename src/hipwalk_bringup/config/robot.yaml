# Leg parameters, Table 1 of the paper (SI units). Loaded by
# hipwalk_control.core.config.load_config and usable as a ROS 2 params file
# (`--ros-args --params-file robot.yaml`): `/**` applies to every node.
/**:
  ros__parameters:
    robot:
      gravity_mps2: 9.81              # g, m/s^2
      upper_length_m: 0.408        # l1, hip to knee
      upper_mass_kg: 0.67          # m1
      upper_com_m: 0.1523          # lc1, hip to upper-leg centre of mass
      upper_inertia_kgm2: 0.0108   # I1, about the upper-leg centre of mass
      lower_length_m: 0.4195       # l2, knee to foot
      lower_mass_kg: 0.22          # m2
      lower_com_m: 0.24            # lc2, knee to lower-leg centre of mass
      lower_inertia_kgm2: 0.0053   # I2, about the lower-leg centre of mass
      # Knee stop: theta2 is the knee angle relative to the upper leg;
      # flexion is negative, the stop forbids theta2 > knee_stop_angle_rad
      # (hyperextension). With the leg swung back (theta1 < 0), gravity holds
      # the knee against the stop and the leg moves as one link.
      knee_stop_angle_rad: 0.0        # knee stop: largest theta2 (straight leg), rad
      knee_stop_stiffness_nm_per_rad: 200.0  # knee stop stiffness while penetrating, N m/rad
      knee_stop_damping_nms_per_rad: 2.0  # knee stop damping while penetrating, N m s/rad
