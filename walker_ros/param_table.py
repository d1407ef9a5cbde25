"""Every node's parameters as one declarative table: :class:`Param` rows in a :class:`NodeSpec`.

From the one table come

* the declare calls (:meth:`NodeSpec.declare`: type, default, description, range in the descriptor);
* the validation of what the command line and the params files give, before anything is declared
  (:meth:`NodeSpec.check_overrides`): a wrong type, a value out of range or not among the choices, or a name
  the node does not have is a :class:`~walker_ros.params.ParameterProblem`, which
  :func:`walker_ros.node.run_node` turns into ``refusing to start: parameter 'NAME': expected ...`` and
  exit status 2;
* the run-time rules (:meth:`NodeSpec.guard_changes`): the same type and range checks, and a parameter that
  applies only at start is refused while the node runs ("read at start only: restart the node");
* ``--help`` (:meth:`NodeSpec.help_text`: every parameter with type, default, unit and range) and the
  Markdown rows of ``docs/node_parameters.md`` (:meth:`NodeSpec.markdown`, written by
  ``tools/node_parameters_doc.py``; a test checks that the file is current).

Integers for doubles: ``-p duration:=2`` and ``duration: 2`` in a params file are taken as 2.0 (an integer is
converted where a double, or a double array, is declared), at start and at run time. Nothing else is
converted: a string where a number is declared, a double where an integer is declared, or ``1`` where a
string is declared (quote it: ``-p 'trial_label:="4"'``) is refused.

The module imports rclpy only inside the functions that need it, so that the tables (and ``--help``) load
without ROS.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .params import ParameterProblem, unknown_message

DOUBLE, INTEGER, BOOL, STRING = "double", "integer", "bool", "string"
DOUBLE_ARRAY, INTEGER_ARRAY, STRING_ARRAY = "double[]", "integer[]", "string[]"
TYPES = (DOUBLE, INTEGER, BOOL, STRING, DOUBLE_ARRAY, INTEGER_ARRAY, STRING_ARRAY)

# when a change of the parameter takes effect
START = "start"  # read once at start: a change at run time is refused (restart the node)
AT_ONCE = "at once"  # ros2 param set applies at once
NEXT_RESET = "next reset"  # accepted at run time, used from the next reset (the sim's walker/reset service)
APPLIES = (START, AT_ONCE, NEXT_RESET)

# parameters rclpy declares itself on every node (not in the tables)
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
IGNORED_PREFIXES = ("qos_overrides.",)

_ARTICLE = {
    DOUBLE: "a double",
    INTEGER: "an integer",
    BOOL: "a bool (true/false)",
    STRING: "a string",
    DOUBLE_ARRAY: "a double array",
    INTEGER_ARRAY: "an integer array",
    STRING_ARRAY: "a string array",
}


@dataclass(frozen=True)
class Param:
    """One node parameter. ``default`` None: declared without a value ("unset": NaN, [] or "" at run time)."""

    name: str
    type: str
    default: Any
    description: str
    unit: str = ""  # SI unit of a number ("" for none)
    range: tuple[float, float] | None = None  # inclusive bounds of a number (each element of an array)
    choices: tuple[str, ...] = ()  # allowed values of a string
    applies: str = START

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: type {self.type!r} is not one of {', '.join(TYPES)}")
        if self.applies not in APPLIES:
            raise ValueError(f"{self.name}: applies {self.applies!r} is not one of {', '.join(APPLIES)}")
        if self.default is not None:
            problem = self.problem(self.default)
            if problem:
                raise ValueError(f"{self.name}: default {self.default!r}: {problem}")

    @property
    def unset_allowed(self) -> bool:
        """NaN / empty is a legal value (the node reads it as "unset")."""
        return self.default is None or (isinstance(self.default, float) and math.isnan(self.default))

    def expected(self) -> str:
        """What a value must be, in words: 'a double (m) in 0.01 .. 5'."""
        text = _ARTICLE[self.type]
        if self.unit:
            text += f" ({self.unit})"
        if self.range is not None:
            text += f" in {_num(self.range[0])} .. {_num(self.range[1])}"
        if self.choices:
            text += f", one of {', '.join(self.choices)}"
        return text

    def convert(self, value: Any) -> Any:
        """``value`` as this parameter's type (an int for a double: a float); raises ParameterProblem."""
        if self.type == DOUBLE and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif (
            self.type == DOUBLE_ARRAY
            and isinstance(value, (list, tuple))
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        ):
            value = [float(v) for v in value]
        problem = self.problem(value)
        if problem:
            raise ParameterProblem(f"parameter '{self.name}': expected {self.expected()}, got {problem}")
        return value

    def problem(self, value: Any) -> str:
        """'' when ``value`` is legal, else what it is ('string 'abc'', '7 (out of range)')."""
        if not _is_type(self.type, value):
            return f"{_type_of(value)} {_short(value)}"
        items = value if isinstance(value, (list, tuple)) else [value]
        if self.type in (DOUBLE, INTEGER, DOUBLE_ARRAY, INTEGER_ARRAY) and self.range is not None:
            low, high = self.range
            for v in items:
                if isinstance(v, float) and math.isnan(v) and self.unset_allowed:
                    continue
                if not (low <= v <= high):
                    return f"{_short(v)} (out of range)"
        if self.type == STRING and self.choices and value not in self.choices:
            return f"{_short(value)} (not one of the choices)"
        return ""

    def default_text(self) -> str:
        if self.default is None:
            return "unset"
        if isinstance(self.default, bool):
            return "true" if self.default else "false"
        if isinstance(self.default, str):
            return f'"{self.default}"' if self.default == "" else self.default
        if isinstance(self.default, float):
            return (
                "NaN"
                if math.isnan(self.default)
                else f"{self.default:g}"
                if abs(self.default) < 1e6
                else f"{self.default:.6g}"
            )
        if isinstance(self.default, (list, tuple)):
            return "[" + ", ".join(str(v) if v != "" else '""' for v in self.default) + "]"
        return str(self.default)


def _is_type(type_: str, value: Any) -> bool:
    def number(v: Any, integer: bool) -> bool:
        if isinstance(v, bool):
            return False
        return isinstance(v, int) if integer else isinstance(v, float)

    if type_ == DOUBLE:
        return number(value, False)
    if type_ == INTEGER:
        return number(value, True)
    if type_ == BOOL:
        return isinstance(value, bool)
    if type_ == STRING:
        return isinstance(value, str)
    if not isinstance(value, (list, tuple)):
        return False
    element = {
        DOUBLE_ARRAY: lambda v: number(v, False),
        INTEGER_ARRAY: lambda v: number(v, True),
        STRING_ARRAY: lambda v: isinstance(v, str),
    }[type_]
    return all(element(v) for v in value)


def _num(value: float) -> str:
    """A bound as written: 2147483647, 1e+07 -> 10000000, 0.01."""
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e12 else f"{value:g}"


def _type_of(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        kinds = sorted({_type_of(v) for v in value})
        return f"{'/'.join(kinds) or 'empty'} array"
    return type(value).__name__


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "...'"


@dataclass(frozen=True)
class NodeSpec:
    """A node: its default name, executables, one-line summary and parameter table."""

    name: str  # default node name (walker_sim)
    executables: tuple[str, ...]  # console script and ros2 run name (walker-sim, sim)
    summary: str
    params: tuple[Param, ...]
    notes: str = ""  # one paragraph after the table in --help and the docs
    by_name: dict[str, Param] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"{self.name}: parameters declared twice: {', '.join(duplicates)}")
        object.__setattr__(self, "by_name", {p.name: p for p in self.params})

    def __getitem__(self, name: str) -> Param:
        return self.by_name[name]

    # --- validation ---------------------------------------------------------------------------------
    def check_values(self, values: Mapping[str, Any], node_name: str | None = None) -> dict[str, Any]:
        """The given values converted to their declared types; ParameterProblem for an unknown name, a
        wrong type or a value out of range (the first problem, by name)."""
        unknown = sorted(
            n
            for n in values
            if n not in self.by_name and n not in RCLPY_PARAMETERS and not n.startswith(IGNORED_PREFIXES)
        )
        if unknown:
            raise ParameterProblem(unknown_message(node_name or self.name, unknown, self.by_name))
        return {n: (self.by_name[n].convert(v) if n in self.by_name else v) for n, v in sorted(values.items())}

    def check_overrides(self, node: Any) -> None:
        """Check and convert (int -> double) the command line's and the params files' values for ``node``,
        in place, before they are declared."""
        from rclpy.parameter import Parameter

        overrides = getattr(node, "_parameter_overrides", None)
        if overrides is None:
            return
        given = {n: p.value for n, p in overrides.items() if p.type_ != Parameter.Type.NOT_SET}
        converted = self.check_values(given, node.get_name())
        for name, value in converted.items():
            if name in self.by_name and value is not given[name]:
                overrides[name] = Parameter(name, _rclpy_type(self.by_name[name].type), value)

    def declare(self, node: Any) -> None:
        """Check the overrides, declare every parameter of the table on ``node``, give the unset ones their
        empty value, and install the run-time checks. Call it first in the node's ``__init__``."""
        from .params import declared

        self.check_overrides(node)
        for p in self.params:
            if p.default is None:
                node.declare_parameter(p.name, _rclpy_type(p.type), self.descriptor(p))
            else:
                node.declare_parameter(p.name, p.default, self.descriptor(p))
        declared(node)
        self.guard_changes(node)

    def descriptor(self, p: Param) -> Any:
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        d = ParameterDescriptor(description=self.describe(p), read_only=False)
        if p.range is not None and not p.unset_allowed:
            if p.type in (DOUBLE, DOUBLE_ARRAY):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(p.range[0]), to_value=float(p.range[1]), step=0.0)
                ]
            elif p.type in (INTEGER, INTEGER_ARRAY):
                d.integer_range = [IntegerRange(from_value=int(p.range[0]), to_value=int(p.range[1]), step=1)]
        return d

    def describe(self, p: Param) -> str:
        parts = [p.description]
        if p.unit:
            parts.append(f"unit {p.unit}")
        if p.choices:
            parts.append(f"one of {', '.join(p.choices)}")
        parts.append(f"applies {'at start only' if p.applies == START else p.applies}")
        return "; ".join(parts)

    def guard_changes(self, node: Any) -> None:
        """At run time: an int for a double is converted (a pre-set callback); a wrong type, a value out of range
        and a change of a start-only parameter are refused with the reason (an on-set callback: SetParameters'
        answer is ``successful: false`` with it, the node goes on)."""
        from rcl_interfaces.msg import SetParametersResult
        from rclpy.parameter import Parameter

        spec = self

        def pre_set(parameters: list[Any]) -> list[Any]:
            out = []
            for prm in parameters:
                p = spec.by_name.get(prm.name)
                if p is not None and p.type in (DOUBLE, DOUBLE_ARRAY) and prm.type_ != Parameter.Type.NOT_SET:
                    try:
                        value = p.convert(prm.value)
                    except ParameterProblem:
                        value = prm.value  # refused by on_set with the reason
                    if value is not prm.value:
                        prm = Parameter(p.name, _rclpy_type(p.type), value)
                out.append(prm)
            return out

        def on_set(parameters: list[Any]) -> Any:
            for prm in parameters:
                p = spec.by_name.get(prm.name)
                if p is None or prm.type_ == Parameter.Type.NOT_SET:
                    continue
                if p.applies == START and getattr(node, "_walker_started", False):
                    return SetParametersResult(
                        successful=False, reason=f"parameter '{p.name}' is read at start only: restart the node"
                    )
                if isinstance(prm.value, float) and math.isnan(prm.value) and p.unset_allowed:
                    continue
                try:
                    p.convert(prm.value)
                except ParameterProblem as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            return SetParametersResult(successful=True)

        node.add_pre_set_parameters_callback(pre_set)
        node.add_on_set_parameters_callback(on_set)

    # --- params files --------------------------------------------------------------------------------
    def applicable_sections(self, data: Mapping[str, Any], fq_name: str) -> list[str]:
        """The node-name keys of a params file's mapping that apply to the node ``fq_name`` (/ns/name)."""
        return [key for key in data if section_applies(str(key), fq_name)]

    # --- documentation -------------------------------------------------------------------------------
    def help_text(self, prog: str) -> str:
        lines = [
            f"usage: {prog} [--help] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE ...] "
            f"[-r __ns:=/NS] [-r __node:=NAME]]",
            "",
            f"{self.summary}",
            "",
            f"ROS 2 node {self.name}; parameters (-p NAME:=VALUE; an integer is taken for a double):",
        ]
        width = max(len(p.name) for p in self.params) if self.params else 10
        for p in self.params:
            head = f"  {p.name:<{width}}  {p.type:<9} default {p.default_text()}"
            if p.unit:
                head += f" {p.unit}"
            lines.append(head)
            extra = []
            if p.range is not None:
                extra.append(f"range {_num(p.range[0])} .. {_num(p.range[1])}")
            if p.choices:
                extra.append(f"one of {', '.join(p.choices)}")
            if p.applies != START:
                extra.append(f"applies {p.applies}")
            body = p.description + (f" ({'; '.join(extra)})" if extra else "")
            lines.extend(textwrap.wrap(body, 100, initial_indent="      ", subsequent_indent="      "))
        lines += [
            "",
            "Bad parameters (wrong type, out of range, unknown name, a params file with no section for "
            "this node) refuse the start with exit status 2. Parameters marked 'applies at once' or "
            "'applies next reset' can be changed at run time (ros2 param set); the others are read at "
            "start only.",
        ]
        if self.notes:
            lines += [""] + textwrap.wrap(self.notes, 100)
        return "\n".join(lines) + "\n"

    def markdown(self) -> str:
        out = [
            f"## {self.name} (`{'`, `'.join(self.executables)}`)",
            "",
            self.summary,
            "",
            "| parameter | type | default | unit | range / choices | applies | description |",
            "|---|---|---|---|---|---|---|",
        ]
        for p in self.params:
            bounds = (
                f"{_num(p.range[0])} .. {_num(p.range[1])}"
                if p.range is not None
                else ", ".join(p.choices)
                if p.choices
                else ""
            )
            cells = [
                f"`{p.name}`",
                p.type,
                f"`{p.default_text()}`",
                p.unit,
                bounds,
                p.applies,
                p.description.replace("|", "\\|"),
            ]
            out.append("| " + " | ".join(cells) + " |")
        if self.notes:
            out += ["", self.notes]
        return "\n".join(out) + "\n"


def section_applies(key: str, fq_name: str) -> bool:
    """Whether a params-file key (``/**``, ``/**/walker_sim``, ``walker_sim``, ``/rig1/*``) names the node
    ``fq_name``: rcl's rules, ``**`` any number of namespace tokens, ``*`` one token."""
    key = key if key.startswith("/") else "/" + key
    pattern = ""
    for token in key.strip("/").split("/"):
        if token == "**":
            pattern += r"(/[^/]+)*"
        elif token == "*":
            pattern += r"/[^/]+"
        else:
            pattern += "/" + re.escape(token).replace(r"\*", "[^/]*")
    return re.fullmatch(pattern or "/", fq_name) is not None


def _rclpy_type(type_: str) -> Any:
    from rclpy.parameter import Parameter

    t = Parameter.Type
    return {
        DOUBLE: t.DOUBLE,
        INTEGER: t.INTEGER,
        BOOL: t.BOOL,
        STRING: t.STRING,
        DOUBLE_ARRAY: t.DOUBLE_ARRAY,
        INTEGER_ARRAY: t.INTEGER_ARRAY,
        STRING_ARRAY: t.STRING_ARRAY,
    }[type_]


def markdown_document(specs: Iterable[NodeSpec]) -> str:
    """``docs/node_parameters.md``: every node's table (written by tools/node_parameters_doc.py)."""
    parts = [
        "# Node parameters",
        "",
        "Generated from the nodes' parameter tables (`walker_ros/param_table.py`, one `NodeSpec` per "
        "node) by `python tools/node_parameters_doc.py`; `test/test_param_tables.py` checks that this file "
        "is current and that every shipped params file matches the tables.",
        "",
        "Set a parameter with `--ros-args -p NAME:=VALUE` or a params file (`--params-file FILE`, "
        "`NODE_NAME: {ros__parameters: {...}}`, as `ros2 param dump` writes; `/**/walker_sim` = any "
        "namespace). An integer is taken for a double (`duration:=2` is 2.0 s); every other type mismatch, "
        "a value out of range, an unknown name and a params file with no section for the node refuse the "
        "start (`refusing to start: ...`, exit status 2). *applies*: `start` = read once at start (a change "
        "at run time is refused), `at once` = `ros2 param set` takes effect at once, `next reset` = from the "
        "simulator's next reset.",
        "",
        "Every node, the same way (`walker_ros/node.py`, `run_node`):",
        "",
        "* `--help` (also `ros2 run <pkg> <exe> --help`) prints the usage and this table and exits 0, "
        "without starting ROS or writing anything.",
        "* SIGINT (Ctrl-C) and SIGTERM stop the node within about a second, exit status 0: the spin loop "
        "ends, the node's last messages and log lines go out while the ROS context is still valid, then it "
        "is shut down. A second signal ends the process at once; one within 0.3 s of the first is the "
        "same Ctrl-C reaching the node twice (a terminal signals `ros2 launch` and its nodes, and launch "
        "passes it on) and is one request to stop. The DDS teardown at the end is bounded at 1 s (a Fast DDS "
        "deadlock, docs/faults.md): then one line says so and the process ends with its status.",
        "* A finite run ends by itself: the simulator and the DAQ node with `duration` > 0, the replay at the "
        "end of the bag, exit 0 (`exit_on_end:=false`: they stay up until stopped).",
        "* Every node logs one line when it starts.",
        "",
    ]
    for spec in specs:
        parts.append(spec.markdown())
    return "\n".join(parts)


def parse_help_request(args: Sequence[str]) -> bool:
    """``-h`` or ``--help`` before ``--ros-args`` (or anywhere outside a --ros-args section)."""
    in_ros = False
    for a in args[1:]:
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif not in_ros and a in ("-h", "--help"):
            return True
    return False


def launch(spec: NodeSpec, module: str, argv: Sequence[str] | None = None) -> int:
    """A node's console script: ``--help`` from the table alone (no rclpy, no node module: well under a
    second), else ``module.main(argv)``."""
    import importlib
    import os
    import sys

    args = list(argv) if argv is not None else list(sys.argv)
    if parse_help_request(args):
        sys.stdout.write(spec.help_text(os.path.basename(args[0]) if args else spec.name))
        sys.stdout.flush()
        return 0
    code = int(importlib.import_module(module).main(args) or 0)
    from .process_exit import exit_now

    exit_now(code)
    return code  # pragma: no cover - exit_now does not return
