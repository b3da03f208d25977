<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>us_common</name>
  <version>0.1.0</version>
  <description>Shared node toolkit: robot description, geometry and parameter specs (ROS-free); message conversions, QoS profiles, parameter declaration, the node main and test helpers (us_common.ros)</description>
  <maintainer email="dev@us-scan.example">us-scan developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS-free part -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>  <!-- pybullet_data: the Panda URDF and meshes -->
  <!-- us_common.ros -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>  <!-- us_common.ros.fuzzing: hostile messages for tests -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
