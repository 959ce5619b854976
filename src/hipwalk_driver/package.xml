<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hipwalk_driver</name>
  <version>0.1.0</version>
  <description>Bridge between the hipwalk Arduino (sensors in, valve current out, over serial) and the ROS graph.</description>
  <maintainer email="dev@hipwalk.invalid">hipwalk developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>hipwalk_msgs</exec_depend>
  <exec_depend>hipwalk_control</exec_depend>
  <exec_depend>hipwalk_sim</exec_depend>
  <!-- The configuration (hipwalk_bringup/config, incl. driver.yaml) is needed at run time but
       not declared here: hipwalk_bringup starts this driver in hardware mode (no cycles). -->
  <exec_depend>python3-serial</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
