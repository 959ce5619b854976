<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hipwalk_sim</name>
  <version>0.1.0</version>
  <description>Plant simulator of the pneumatically hip-actuated leg: offline closed loop and a ROS node that stands in for the Arduino driver.</description>
  <maintainer email="dev@hipwalk.invalid">hipwalk developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>hipwalk_msgs</exec_depend>
  <exec_depend>hipwalk_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- tune also needs optuna, dask and distributed: pinned in requirements/python.txt
       (scripts/setup.sh installs them). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
