#!/usr/bin/env python3
"""Test node: serve walker_msgs/srv/ResetSimulation until SIGINT.

  reset_service.py --service /name

Replies success=True for model "", "hunt_crossley" or "impact" (False
otherwise) and message "n=<len(initial_state)> sum=<sum> model=<model or keep>".
Prints "READY" once the service exists; exits with 0 on SIGINT.
"""

import argparse
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from walker_msgs.srv import ResetSimulation

MODELS = ('', 'hunt_crossley', 'impact')


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--service', required=True)
    args = parser.parse_args(rclpy.utilities.remove_ros_args(sys.argv)[1:])

    rclpy.init()
    node = rclpy.create_node('test_reset_service')

    def handle(request, response):
        state = list(request.initial_state)
        response.success = request.model in MODELS
        response.message = 'n=%d sum=%g model=%s' % (len(state), sum(state), request.model or 'keep')
        return response

    node.create_service(ResetSimulation, args.service, handle)
    print('READY', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
