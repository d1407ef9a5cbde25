"""Data acquisition for the passive dynamic walker testbed: the HM2L rig's Quanser Q8 (or an emulated Q8
driven by the walker model, or a recorded bag) on the simulator's topic contract. See walker_daq/README.md;
the ROS 2 node is :mod:`walker_daq.daq_node`."""
