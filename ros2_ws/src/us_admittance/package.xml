<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>us_admittance</name>
  <version>0.1.0</version>
  <description>Cartesian admittance control, Pinocchio differential IK and safety supervisor, with admittance_node</description>
  <maintainer email="dev@us-scan.example">us-scan developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- the default robot model (robot.urdf_path empty), rest posture, parameter specs, node toolkit -->
  <exec_depend>us_common</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- tests drive the controller against the simulator -->
  <test_depend>us_sim_bridge</test_depend>
  <test_depend>python3-yaml</test_depend>
  <test_depend>rosgraph_msgs</test_depend>
  <test_depend>builtin_interfaces</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
