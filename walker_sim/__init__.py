"""Simulation of the passive dynamic walker (compass gait on a ramp) and its ROS 2 node."""
