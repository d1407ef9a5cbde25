"""Visualisation helpers (ROS-free): the Foxglove 3-D scene and layout of the walker."""
