"""The ROS side of the node toolkit (needs rclpy): `conversions`, `qos`, `parameters`, `node_main`, `testing`."""
