"""The testbed's ROS 2 interface, shared by every node package (walker_sim, walker_daq, walker_analysis).

- :mod:`walker_ros.contract`: the topic contract -- names, message types, QoS, trial events -- as plain data
  (ROS-free; the rig, the bags and the analysis read it too).
- The node runtime (imports rclpy): :mod:`~walker_ros.node` (run a node, signals, clean exits),
  :mod:`~walker_ros.param_table` and :mod:`~walker_ros.params` (declared parameters, refusals),
  :mod:`~walker_ros.qos`, :mod:`~walker_ros.messages`, :mod:`~walker_ros.stamps`, :mod:`~walker_ros.process_exit`.
- :mod:`walker_ros.ros2_shim`: the ``ros2`` command of a pip-only install (``ros2 run`` through the ament index).

It imports none of the other packages, so they import it without a cycle (``.importlinter``).
"""
