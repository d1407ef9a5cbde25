"""``ros2`` of the pip-only set-up: ``ros2 run <pkg> <exe> [args ...]`` and ``ros2 pkg prefix <pkg>`` through the
ament index, where no ROS 2 command line is installed.

ros2cli and launch_ros are not on PyPI, so the pip set-up (``make setup``) has no ``ros2``; this module is what
``.venv/bin/ros2`` runs. It never shadows a real ROS 2 install: when another ``ros2`` is on PATH, or ros2cli is
importable, it hands the whole command line to that one. Otherwise:

* ``ros2 run <pkg> <exe> [args ...]`` execs ``<prefix>/lib/<pkg>/<exe>`` of the package's ament index prefix,
  the arguments passed through (exit status: the executable's; 1 when the package or executable is unknown);
* ``ros2 pkg prefix <pkg>`` prints the package's prefix;
* every other verb exits 2 and names the project's command that does the job here.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Sequence
from pathlib import Path

EQUIVALENTS = {
    "launch": "`make run` (tools/run_trial.sh: sim + analysis + monitor + recorder) or the walker-* nodes by hand",
    "bag": "walker-bag (info, export, import, repair, play, record) and walker-record / walker-replay",
    "topic": "walker-monitor (the sensor topics and the gait, live) or walker-foxglove",
    "param": "--ros-args -p name:=value / --params-file on the walker-* nodes; walker-<node> --help lists them",
    "service": "walker-calibrate (the DAQ's calibration services)",
}
USAGE = """usage: ros2 run <package> <executable> [args ...]
       ros2 pkg prefix <package>

The walker testbed's stand-in for the ROS 2 command line in the pip-only set-up (no ros2cli installed):
'run' starts <prefix>/lib/<package>/<executable> of the ament index, 'pkg prefix' prints the prefix.
Every other verb needs a ROS 2 install (ros2cli); the project's equivalents:
""" + "".join(f"  {verb:8s} {what}\n" for verb, what in EQUIVALENTS.items())


def _other_ros2() -> str | None:
    """Another ``ros2`` executable on PATH (a ROS 2 install), not this stand-in."""
    me = Path(sys.argv[0]).resolve() if sys.argv and sys.argv[0] else None
    for folder in os.environ.get("PATH", "").split(os.pathsep):
        candidate = Path(folder or ".") / "ros2"
        try:
            if (
                candidate.is_file()
                and os.access(candidate, os.X_OK)
                and candidate.resolve() != me
                and b"walker_ros.ros2_shim" not in candidate.read_bytes()[:4096]
            ):
                return str(candidate)
        except OSError:
            continue
    return None


def _prefix(package: str) -> Path | None:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(package))
    except (PackageNotFoundError, ValueError):
        return None


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    other = _other_ros2()
    if other is not None:
        try:
            os.execv(other, [other, *args])
        except OSError as exc:  # (e.g. its interpreter is gone: a removed virtual environment)
            print(f"ros2: {other} does not run ({exc.strerror}); not using it", file=sys.stderr)
    if importlib.util.find_spec("ros2cli") is not None:
        from ros2cli.cli import main as ros2cli_main

        return int(ros2cli_main() or 0)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE, end="")
        return 0
    verb, rest = args[0], args[1:]
    if verb == "run":
        if not rest or rest[0] in ("-h", "--help") or len(rest) < 2:
            print(USAGE, end="", file=sys.stdout if rest[:1] in (["-h"], ["--help"]) else sys.stderr)
            return 0 if rest[:1] in (["-h"], ["--help"]) else 2
        package, executable, passed = rest[0], rest[1], rest[2:]
        prefix = _prefix(package)
        if prefix is None:
            print(
                f"Package '{package}' not found (ament index: AMENT_PREFIX_PATH="
                f"{os.environ.get('AMENT_PREFIX_PATH', '')!r}; source .venv/walker_env.sh)",
                file=sys.stderr,
            )
            return 1
        path = prefix / "lib" / package / executable
        if not (path.is_file() and os.access(path, os.X_OK)):
            found = sorted(p.name for p in (prefix / "lib" / package).glob("*") if os.access(p, os.X_OK))
            print(
                f"No executable '{executable}' in package '{package}' (has: {', '.join(found) or 'none'})",
                file=sys.stderr,
            )
            return 1
        os.execv(str(path), [str(path), *passed])
    if verb == "pkg" and rest[:1] == ["prefix"] and len(rest) == 2:
        prefix = _prefix(rest[1])
        if prefix is None:
            print(f"Package not found: {rest[1]}", file=sys.stderr)
            return 1
        print(prefix)
        return 0
    hint = EQUIVALENTS.get(verb, "see `ros2 --help`")
    print(
        f"ros2 {verb}: needs a ROS 2 install (ros2cli), which the pip-only set-up does not have; here use {hint}",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    sys.exit(main())
