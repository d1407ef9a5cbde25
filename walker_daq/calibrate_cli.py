"""``walker-calibrate``: the calibration procedure of thesis 3.5 from a terminal, against a running DAQ node.

    walker-calibrate encoders        # feet locked together (rod through the feet): zero the encoders
    walker-calibrate inclinometer    # walker standing still on the ramp: zero the inclinometer (alpha/2), 20 s
    walker-calibrate show [FILE]     # print a calibration file (default walker_daq_calibration.yaml)

``encoders`` and ``inclinometer`` call the DAQ node's std_srvs/Trigger services ``walker/calibrate_encoders``
and ``walker/calibrate_inclinometer`` (``--namespace`` if the node runs in one), print the node's answer
(zero counts; the inclinometer's mean and spread over the stand) and exit 0 on success, 1 when the node
refused (legs moving, walker not standing still, no data) or did not answer, 2 on a usage error.
The node writes the calibration file (its ``calibration_file`` parameter) and publishes it as a
``calibrated`` event on walker/events, so it is recorded with the trial.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from walker_ros import contract

SERVICES = {"encoders": contract.CALIBRATE_ENCODERS.name, "inclinometer": contract.CALIBRATE_INCLINOMETER.name}


def _call(service: str, timeout: float, wait: float, ros_args: list[str] | None = None) -> tuple[bool, str]:
    import rclpy
    from rclpy.client import Client
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    try:
        rclpy.init(args=["walker-calibrate", "--ros-args", *ros_args] if ros_args else None)
    except Exception as exc:  # noqa: BLE001 - rclpy's argument errors: one line, not a traceback
        raise ValueError(f"--ros-args: {exc}") from None
    node = Node("walker_calibrate")
    try:
        client: Client[Any, Any] = node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=wait):
            return False, f"service {service} not available after {wait:g} s: is the DAQ node (walker-daq) running?"
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                return False, f"no answer from {service} within {timeout:g} s"
            rclpy.spin_once(node, timeout_sec=0.1)
        result = future.result()
        if result is None:
            return False, f"{service} failed: {future.exception()!r}"
        return bool(result.success), str(result.message)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:  # ROS arguments (remaps, e.g. -r __ns:=/rig1) go to rclpy
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i + 1 :]
    parser = argparse.ArgumentParser(
        prog="walker-calibrate",
        description=__doc__.split("\n\n")[0],
        epilog="ROS arguments after --ros-args (e.g. -r __ns:=/rig1) are passed to "
        "the node that calls the DAQ's service",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_text in (
        ("encoders", "zero the encoders (feet locked together, alpha = 0)"),
        ("inclinometer", "zero the inclinometer on a standing walker (reads alpha/2)"),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--namespace", default="", help="namespace of the DAQ node's services")
        p.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for the answer (default 120)")
        p.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the service (default 10)")
    show = sub.add_parser("show", help="print a calibration file")
    show.add_argument("file", nargs="?", default="walker_daq_calibration.yaml")
    args = parser.parse_args(argv)

    if args.command == "show":
        from .rig.calibration import CalibrationError, load_calibration

        try:
            load_calibration(args.file)
        except CalibrationError as exc:
            print(f"walker-calibrate: {exc}", file=sys.stderr)
            return 1
        print(Path(args.file).read_text(), end="")
        return 0

    for name in ("timeout", "wait"):
        if not getattr(args, name) > 0:
            print(f"walker-calibrate: --{name} must be > 0 s, got {getattr(args, name)}", file=sys.stderr)
            return 2
    service = SERVICES[args.command]
    if args.namespace:
        service = args.namespace.rstrip("/") + "/" + service
    try:
        ok, message = _call(service, args.timeout, args.wait, ros_args)
    except ValueError as exc:
        print(f"walker-calibrate: {exc}", file=sys.stderr)
        return 2
    print(message, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
