"""Cartesian admittance control, Pinocchio differential IK and safety supervisor, with admittance_node."""
