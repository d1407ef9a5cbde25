"""The analysis layer's ROS 2 nodes: live gait analysis (``analysis_node``), the monitor (``console_monitor``,
its figure ``monitor_plot``). The computation lives below, in :mod:`walker_analysis.gait`."""
