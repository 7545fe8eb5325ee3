<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sinaflex_master_analysis</name>
  <version>0.1.0</version>
  <description>Offline workspace and dexterity reports of the Sinaflex master handles: synthetic joint sweeps and replays of recorded MCAP bags.</description>
  <maintainer email="maintainers@sinaflex-console.org">Sinaflex master console developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sinaflex_master_kinematics</exec_depend>
  <exec_depend>sinaflex_master_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <!-- mcap, mcap-ros2-support, rosbags, dask, distributed and optuna come from PyPI at the
       pinned versions (requirements/requirements.txt, installed by scripts/setup). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-plotly</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
