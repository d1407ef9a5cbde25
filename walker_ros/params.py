"""Parameters every node handles the same way (used by :func:`walker_ros.node.run_node`).

* :func:`check_params_files`: ``--ros-args --params-file PATH`` must name a readable YAML mapping, checked
  before ``rclpy.init`` (which otherwise dies with an RCLError traceback): ``refusing to start`` and exit 2.
* Unknown parameters: ``-p walker.legmass:=-1.0`` (a typo of ``walker.leg_mass``) would be ignored at start
  (rclpy drops overrides of undeclared names) and refused at run time with the empty reason
  ``Invalid access to undeclared parameter(s): []`` (rclpy's generator consumed by ``any``).
  :func:`check_overrides` refuses such a name at start and :func:`guard_undeclared` at run time, both naming
  it and the closest declared name (difflib).
* ``ros2 param dump`` round trip: rclpy's GetParameters answers nothing at all when one requested parameter
  was declared without a value, so a dump printed ``ros__parameters: {}``. :func:`fill_unset` gives every
  such parameter the empty value of its type (NaN for a double, [] for an array, "" for a string), which
  the nodes read as "unset"; a dump then lists every parameter and loads back with ``--params-file``.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

IGNORED_PREFIXES = ("qos_overrides.",)  # rclpy's QoS override parameters, declared by publishers on demand


class ParameterProblem(ValueError):
    """Bad parameters given to a node: run_node refuses to start with this message (exit 2)."""


def closest(name: str, known: Iterable[str]) -> str | None:
    """The declared name closest to ``name`` (difflib ratio >= 0.6), or None."""
    match = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return match[0] if match else None


def unknown_message(node_name: str, names: Sequence[str], known: Iterable[str]) -> str:
    known = sorted(known)
    parts = []
    for name in names:
        near = closest(name, known)
        parts.append(f"'{name}'" + (f" (did you mean '{near}'?)" if near else ""))
    return f"{node_name} has no parameter {', '.join(parts)}"


def params_files(args: Sequence[str]) -> list[str]:
    """The paths of ``--params-file`` in the ``--ros-args`` sections of ``args``."""
    files, in_ros, i = [], False, 0
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a == "--params-file" and i + 1 < len(args):
            files.append(args[i + 1])
            i += 1
        i += 1
    return files


def check_params_files(args: Sequence[str]) -> None:
    """ParameterProblem naming the file and what is wrong with it (missing, unreadable, not YAML, not a
    mapping of node names to ``ros__parameters``)."""
    import yaml

    for path in params_files(args):
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ParameterProblem(f"--params-file {path}: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ParameterProblem(f"--params-file {path}: cannot read it ({exc.__class__.__name__}: {exc})") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            raise ParameterProblem(f"--params-file {path}: not valid YAML{where}") from None
        if not isinstance(data, dict) or not all(isinstance(v, dict) and "ros__parameters" in v for v in data.values()):
            raise ParameterProblem(
                f"--params-file {path}: expected '<node name>: {{ros__parameters: {{...}}}}' "
                "entries (as `ros2 param dump` writes)"
            )


def _declared(node: Any) -> set[str]:
    return set(node._parameters)  # rclpy keeps no public list of the declared names


def check_overrides(node: Any) -> None:
    """ParameterProblem when the command line or a params file sets a parameter the node does not declare."""
    declared = _declared(node)
    given = getattr(node, "_parameter_overrides", {}) or {}
    unknown = sorted(n for n in given if n not in declared and not n.startswith(IGNORED_PREFIXES))
    if unknown:
        raise ParameterProblem(unknown_message(node.get_name(), unknown, declared))


def guard_undeclared(node: Any) -> None:
    """At run time, setting an undeclared parameter is refused with its name and the closest known one."""
    from rclpy.exceptions import ParameterNotDeclaredException

    class UnknownParameter(ParameterNotDeclaredException):
        # a ParameterNotDeclaredException: rclpy's SetParameters service turns it into the reply's reason
        def __init__(self, message: str):
            Exception.__init__(self, message)
            self.message = message

        def __str__(self) -> str:
            return self.message

    def pre_set(parameters: list[Any]) -> list[Any]:
        declared = _declared(node)
        unknown = [p.name for p in parameters if p.name not in declared]
        if unknown:
            raise UnknownParameter(unknown_message(node.get_name(), unknown, declared))
        return parameters

    node.add_pre_set_parameters_callback(pre_set)


def empty_value(type_: Any) -> Any:
    """The "unset" value of a parameter type: NaN, [], "" (None: the type has none)."""
    from rclpy.parameter import Parameter

    t = Parameter.Type
    return {
        t.DOUBLE: math.nan,
        t.STRING: "",
        t.DOUBLE_ARRAY: [],
        t.INTEGER_ARRAY: [],
        t.BOOL_ARRAY: [],
        t.STRING_ARRAY: [],
        t.BYTE_ARRAY: [],
    }.get(type_)


def is_unset(value: Any) -> bool:
    """None, NaN or an empty array/string: a parameter left unset (see :func:`fill_unset`)."""
    if value is None:
        return True
    if isinstance(value, float):
        return math.isnan(value)
    if isinstance(value, (str, bytes)):
        return value == ""
    try:
        return len(value) == 0
    except TypeError:
        return False


def declared(node: Any) -> None:
    """A node's call at the end of its declarations, before its callbacks and threads start: the unset
    parameters get their empty values (:func:`fill_unset`) and an unknown parameter refuses the start
    (:func:`check_overrides`) before anything runs. run_node does both again (a no-op then)."""
    fill_unset(node)
    check_overrides(node)


def fill_unset(node: Any) -> list[str]:
    """Give every parameter declared without a value the empty value of its declared type; the names.

    Call it right after declaring, before registering on-set callbacks (it sets parameters). A parameter
    file written by ``ros2 param dump`` holds ``[]`` for an empty array, which rclpy reads as "no value":
    this puts the typed empty value back, so the round trip reproduces the configuration.
    """
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.parameter import Parameter

    filled = []
    for name in sorted(_declared(node)):
        try:
            node.get_parameter(name)
            continue
        except ParameterUninitializedException:
            pass
        descriptor = node.describe_parameter(name)
        type_ = Parameter.Type(descriptor.type)
        value = empty_value(type_)
        if value is None:
            continue
        node.set_parameters([Parameter(name, type_, value)])
        filled.append(name)
    return filled
