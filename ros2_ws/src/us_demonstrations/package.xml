<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>us_demonstrations</name>
  <version>0.1.0</version>
  <description>Recorded demonstrations (ROS-free): the recorded topic contract, rosbag2 MCAP writer and reader (rosbags), demonstration cut and training arrays, training IProMP / IntervalIProMP from a folder of bags; recorder_node (rclpy) records the demonstration topics</description>
  <maintainer email="dev@us-scan.example">us-scan developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>us_promp_core</exec_depend>
  <exec_depend>us_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
