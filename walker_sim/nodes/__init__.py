"""The physics layer's ROS 2 node: the simulator behind the rig's topics (``sim_node``)."""
