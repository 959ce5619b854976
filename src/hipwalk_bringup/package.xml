<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hipwalk_bringup</name>
  <version>0.1.0</version>
  <description>Configuration of hipwalk (robot, actuator, gains, gaits) and the entry points that wire the graph.</description>
  <maintainer email="dev@hipwalk.invalid">hipwalk developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>hipwalk_msgs</exec_depend>
  <exec_depend>hipwalk_control</exec_depend>
  <exec_depend>hipwalk_sim</exec_depend>
  <exec_depend>hipwalk_driver</exec_depend>  <!-- hardware mode: the driver node -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
