<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hipwalk_control</name>
  <version>0.1.0</version>
  <description>ROS-free leg, pneumatic and sliding-mode controller core of hipwalk, and the trajectory and force controller nodes.</description>
  <maintainer email="dev@hipwalk.invalid">hipwalk developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>hipwalk_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- The YAML configuration is installed by hipwalk_bringup (share/hipwalk_bringup/config);
       not declared here because hipwalk_bringup depends on this package (no cycles). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
