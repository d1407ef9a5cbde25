#!/usr/bin/env python3
"""Test node: publish a list of messages given as JSON, then spin until SIGINT.

  publish_messages.py --type walker_msgs/msg/GaitStep --topic /t --messages '[{...}, ...]'

Each message dict sets fields by name; nested dicts set nested messages
(e.g. {"header": {"frame_id": "ramp", "stamp": {"sec": 1}}}). The publisher is
RELIABLE + TRANSIENT_LOCAL with a history of all messages. It waits for
--wait-subscribers matched subscriptions before publishing, prints
"READY" after creating the publisher and "PUBLISHED <n>" when done, and exits
with status 0 when stopped with SIGINT.
"""

import argparse
import importlib
import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def message_class(type_name):
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module('%s.%s' % (package, kind)), name)


def fill(msg, values):
    for key, value in values.items():
        if isinstance(value, dict):
            fill(getattr(msg, key), value)
        else:
            setattr(msg, key, value)
    return msg


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--type', required=True)
    parser.add_argument('--topic', required=True)
    parser.add_argument('--messages', required=True, help='JSON list of field dicts')
    parser.add_argument('--wait-subscribers', type=int, default=1)
    parser.add_argument('--wait-timeout', type=float, default=30.0)
    parser.add_argument('--period', type=float, default=0.01)
    args = parser.parse_args(rclpy.utilities.remove_ros_args(sys.argv)[1:])

    cls = message_class(args.type)
    values = json.loads(args.messages)
    rclpy.init()
    node = rclpy.create_node('test_publisher')
    qos = QoSProfile(
        depth=max(1, len(values)),
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    pub = node.create_publisher(cls, args.topic, qos)
    print('READY', flush=True)
    try:
        deadline = time.monotonic() + args.wait_timeout
        while pub.get_subscription_count() < args.wait_subscribers:
            if time.monotonic() > deadline:
                print('no subscriber matched within %.0f s' % args.wait_timeout, file=sys.stderr)
                return 3
            rclpy.spin_once(node, timeout_sec=0.05)
        for v in values:
            pub.publish(fill(cls(), v))
            rclpy.spin_once(node, timeout_sec=args.period)
        print('PUBLISHED %d' % len(values), flush=True)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
