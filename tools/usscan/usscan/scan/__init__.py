"""The autonomous scan without ROS: the closed-loop harness (simulator + controller + perception + navigator)."""
