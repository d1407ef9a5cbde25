"""Data acquisition for the passive dynamic walker testbed: the HM2L rig's Quanser Q8 (or an emulated Q8
driven by the walker model, or a recorded bag) on the topic contract (:mod:`walker_ros.contract`). The rig,
ROS-free, is :mod:`walker_daq.rig`; the bags :mod:`walker_daq.bags`; the ROS 2 nodes :mod:`walker_daq.nodes`
(the DAQ node :mod:`walker_daq.nodes.daq_node`). See walker_daq/README.md."""
