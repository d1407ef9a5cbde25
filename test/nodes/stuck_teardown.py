#!/usr/bin/env python3
"""Test node: a walker node (walker_ros.node.run_node) whose DDS teardown never ends, as in Fast DDS's
teardown deadlock: ``destroy_node`` blocks in a C call that holds the GIL. Logs "READY" once spinning; on
SIGINT its ``shutdown()`` prints "SHUT DOWN" (what the node owns is closed), then the teardown hangs.
"""

import ctypes
import sys

from rclpy.node import Node

from walker_ros.node import exit_now, run_node


class StuckTeardown(Node):
    def __init__(self):
        super().__init__("stuck_teardown")
        self.create_timer(0.2, self._ready)
        self._said = False

    def _ready(self):
        if not self._said:
            self._said = True
            self.get_logger().info("READY")

    def shutdown(self):
        print("SHUT DOWN", flush=True)

    def destroy_node(self):
        ctypes.PyDLL(None).sleep(30)  # holds the GIL, as the deadlocked Fast DDS call does


if __name__ == "__main__":
    exit_now(run_node(StuckTeardown, "stuck_teardown", sys.argv))
