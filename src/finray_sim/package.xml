<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>finray_sim</name>
  <version>0.1.0</version>
  <description>The simulated finray rig (board emulator on a pty, FREM plant) and world (sim_world node, virtual camera).</description>
  <maintainer email="finray@example.org">finray developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>finray_common</exec_depend>
  <exec_depend>finray_design</exec_depend>
  <exec_depend>finray_driver</exec_depend>
  <exec_depend>finray_model</exec_depend>
  <exec_depend>finray_tracker</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
