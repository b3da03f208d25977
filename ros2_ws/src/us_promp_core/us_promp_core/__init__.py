"""Interval interaction ProMP core (ROS-free) and the promp_navigator node."""
