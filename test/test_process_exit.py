"""The bound on a node's DDS teardown (walker_ros/process_exit.py exit_deadline): a block stuck in C code that
holds the GIL (as Fast DDS's teardown deadlock does) still ends the process with the node's status and one
line on stderr; a block that ends in time leaves the process running; a node whose teardown hangs ends 1 s
after its shutdown, status 0."""

import subprocess
import sys
import time

STUCK = """
import ctypes, sys
from walker_ros.process_exit import exit_deadline
print("before", flush=True)
with exit_deadline(int(sys.argv[1]), "[walker_x] DDS teardown (100%)", 0.3):
    ctypes.PyDLL(None).sleep(20)  # holds the GIL: no Python thread could end the process
print("after")
"""

QUICK = """
import time
from walker_ros.process_exit import exit_deadline
with exit_deadline(0, "[walker_x] DDS teardown", 0.2):
    pass
time.sleep(0.6)  # past the deadline: the timers were deleted
print("still running")
raise SystemExit(4)
"""


def _run(source, *args):
    start = time.monotonic()
    out = subprocess.run([sys.executable, "-c", source, *args], capture_output=True, text=True, timeout=30)
    return out, time.monotonic() - start


def test_a_teardown_stuck_holding_the_gil_ends_with_the_nodes_status():
    for code in (0, 3):
        out, wall = _run(STUCK, str(code))
        assert out.returncode == code, out
        assert out.stdout.splitlines() == ["before"]  # flushed before the deadline; the block never ended
        lines = out.stderr.splitlines()
        assert len(lines) == 1 and lines[0].endswith(
            f"[walker_x] DDS teardown (100%) did not end within 0.3 s; ending the process (status {code})"
        ), out.stderr
        assert wall < 10  # not the 20 s of the stuck call


def test_a_teardown_that_ends_in_time_disarms_the_deadline():
    out, _ = _run(QUICK)
    assert out.returncode == 4 and out.stdout.strip() == "still running" and out.stderr == "", out


def test_a_node_whose_dds_teardown_hangs_still_ends_at_once_with_status_0(ros_node):
    """run_node bounds the teardown after SIGINT: exit 0 within 2 s (the 1 s deadline), its shutdown done, and
    one line saying that the teardown did not end."""
    import signal

    from ros_helpers import NODES_DIR

    node = ros_node([sys.executable, str(NODES_DIR / "stuck_teardown.py")], name="stuck_teardown")
    node.wait_for_output("READY", timeout=60, stream="stderr")
    start = time.monotonic()
    node.proc.send_signal(signal.SIGINT)
    rc = node.proc.wait(timeout=20)
    elapsed = time.monotonic() - start
    assert rc == 0 and elapsed < 2.0, (rc, elapsed, node.describe())
    assert "SHUT DOWN" in node.stdout_text()
    err = node.stderr_text()
    assert "[stuck_teardown] DDS teardown did not end within 1 s; ending the process (status 0)" in err, err
    assert "Traceback" not in err
