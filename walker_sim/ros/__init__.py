"""Shared ROS 2 node infrastructure (the only place below the nodes that imports rclpy)."""
