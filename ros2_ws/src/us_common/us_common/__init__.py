"""The shared node toolkit.

ROS-free (imports without rclpy): `robot_description` (the Panda + F/T sensor + probe URDF, probe
geometry, the rest posture), `geometry` (`Pose`), `parameters` (`ParameterSpec`, checks, the
parameter-file check). ROS: `us_common.ros` (message conversions, QoS profiles, parameter
declaration, the node main, test helpers).
"""
