"""How the project's nodes spin: rclpy's EventsExecutor driven by spin_once.

Measured on the 2-core machine with 2 kHz of sensor_msgs/Imu: the EventsExecutor costs ~95 us of CPU per message
against ~190 us for the SingleThreadedExecutor, which is what keeps a Python node level with 1 kHz sensor topics.
With these Kilted wheels its ``spin()`` never runs timer callbacks (and hangs on shutdown), while ``spin_once``
loops work, hence the loop here.
"""

from __future__ import annotations

from typing import Callable

import rclpy
import rclpy.executors


def make_executor():
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except ImportError:  # pragma: no cover - older rclpy
        return rclpy.executors.SingleThreadedExecutor()


def spin(node, until: Callable[[], bool] | None = None, executor=None, period: float = 0.05) -> None:
    """Spin ``node`` until rclpy shuts down (SIGINT/SIGTERM) or ``until()`` is true."""
    executor = executor or make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not (until is not None and until()):
            executor.spin_once(timeout_sec=period)
    finally:
        executor.remove_node(node)


def enable_stack_dumps() -> None:
    """``kill -USR1 <pid>`` prints every thread's Python stack to stderr: where a stuck node is stuck.

    The tests send it before killing a node that did not exit in time, so a CI failure shows the hang.
    """
    import faulthandler
    import signal
    try:
        faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)
    except (AttributeError, ValueError, RuntimeError):  # pragma: no cover - no SIGUSR1 (Windows) / no stderr
        pass
