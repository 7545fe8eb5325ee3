<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sinaflex_master_kinematics</name>
  <version>0.1.0</version>
  <description>Kinematics of the Sinaflex master console handles: a numba-compiled core (forward kinematics, Jacobians, dexterity indices), a live kinematics node for both handles, a console simulator and a CLI.</description>
  <maintainer email="maintainers@sinaflex-console.org">Sinaflex master console developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>sinaflex_master_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- The launch file starts it with the console URDF (TF of both handles). -->
  <exec_depend>robot_state_publisher</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>ament_flake8</test_depend>
  <!-- The URDF is cross-checked by Pinocchio (test/test_urdf.py; pip: pin). -->
  <test_depend>pinocchio</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
