"""ROS 2 nodes of the acquisition and data layer: the DAQ node, the recorder, the replayer (ROS used here only)."""
