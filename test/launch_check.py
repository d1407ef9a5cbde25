"""Static check of ROS 2 XML launch files (launch_ros is not installable here: it needs composition_interfaces,
which has no wheel), against the ament index and the parameters the nodes really declare.

:func:`check_launch_file` returns one line per problem ([] = fine):

* every ``$(var X)`` names a declared ``<arg>``, and every ``<arg>`` is used (a typo on either side shows);
* every ``<node pkg= exec=>`` is an installed executable ``lib/<pkg>/<exec>`` of a package in the ament index;
* its ``name`` follows the project's rule: ``walker_<exec>``;
* every ``<param name=>`` is a parameter the node declares; every ``<param from=>`` file exists, is a
  ``ros__parameters`` file for that node, and names only declared parameters;
* ``$(find-pkg-share P)`` names a package in the ament index.

Only the substitutions the project's files use are understood: ``var``, ``find-pkg-share``, ``equals``, ``eval``.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from pathlib import Path

import yaml

VAR = re.compile(r"\$\(var\s+([A-Za-z0-9_]+)\s*\)")
FIND_SHARE = re.compile(r"\$\(find-pkg-share\s+([A-Za-z0-9_]+)\s*\)")


def node_name_rule(executable: str) -> str:
    """The project's node-name rule: ``walker_`` + the ``ros2 run`` executable name."""
    return f"walker_{executable}"


def flatten(params: Mapping, prefix: str = "") -> dict:
    """``{"emulated": {"seed": 0}}`` -> ``{"emulated.seed": 0}`` (how ROS 2 names nested parameters)."""
    out = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def params_file_entries(path: Path, node: str) -> tuple[dict, list[str]]:
    """The parameters a ``ros__parameters`` file sets for node ``node`` (any namespace), and its problems."""
    problems: list[str] = []
    data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    if not isinstance(data, Mapping) or not data:
        return {}, [f"{path}: not a ros__parameters file"]
    found: dict = {}
    for key, body in data.items():
        target = str(key).rsplit("/", 1)[-1]
        if target not in (node, "**"):
            problems.append(f"{path}: section {key!r} is not for node {node}")
            continue
        if not isinstance(body, Mapping) or set(body) != {"ros__parameters"}:
            problems.append(f"{path}: section {key!r} must hold exactly 'ros__parameters'")
            continue
        found.update(flatten(body["ros__parameters"] or {}))
    return found, problems


def check_launch_file(
    path: Path,
    declared: Callable[[str, str], set[str] | None],
    share_dir: Callable[[str], Path | None],
    lib_dir: Callable[[str], Path | None],
) -> list[str]:
    """Problems of one launch file. ``declared(pkg, exec)``: the node's declared parameter names (None: unknown
    node); ``share_dir(pkg)`` / ``lib_dir(pkg)``: the package's install folders (None: not in the ament index)."""
    path = Path(path)
    problems: list[str] = []
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        return [f"{path}: not XML: {exc}"]
    if root.tag != "launch":
        return [f"{path}: root element is <{root.tag}>, not <launch>"]
    args = {}
    for a in root.iter("arg"):
        if not a.get("name"):
            problems.append(f"{path}: <arg> without a name")
        args[a.get("name")] = a.get("default")
    used: set[str] = set()
    for el in root.iter():
        for attr, value in el.attrib.items():
            for name in VAR.findall(value):
                used.add(name)
                if name not in args:
                    problems.append(f"{path}: <{el.tag} {attr}=...> uses $(var {name}), but no <arg name=\"{name}\">")
            for pkg in FIND_SHARE.findall(value):
                if share_dir(pkg) is None:
                    problems.append(f"{path}: $(find-pkg-share {pkg}): no such package in the ament index")
    for name in args:
        if name not in used:
            problems.append(f"{path}: <arg name=\"{name}\"> is never used")

    def resolve(value: str) -> str:
        value = FIND_SHARE.sub(lambda m: str(share_dir(m.group(1)) or f"<no {m.group(1)}>"), value)
        return VAR.sub(lambda m: args.get(m.group(1)) or "", value)

    for node in root.iter("node"):
        pkg, exe, name = node.get("pkg"), node.get("exec"), node.get("name")
        where = f"{path}: node {pkg}/{exe}"
        lib = lib_dir(pkg) if pkg else None
        if lib is None:
            problems.append(f"{where}: package {pkg!r} is not in the ament index")
            continue
        exe_path = lib / str(exe)
        if not (exe_path.is_file() and os.access(exe_path, os.X_OK)):
            problems.append(f"{where}: no executable {exe_path}")
            continue
        if name != node_name_rule(exe):
            problems.append(f"{where}: name {name!r} breaks the rule walker_<executable> ({node_name_rule(exe)})")
        known = declared(pkg, exe)
        if known is None:
            problems.append(f"{where}: its declared parameters are unknown")
            continue
        for p in node.findall("param"):
            if p.get("from"):
                file = Path(resolve(p.get("from")))
                if not file.is_file():
                    problems.append(f"{where}: parameter file {p.get('from')} ({file}) does not exist")
                    continue
                entries, bad = params_file_entries(file, str(name))
                problems += [f"{where}: {b}" for b in bad]
                problems += [
                    f"{where}: {file.name} sets {k!r}, which the node does not declare"
                    for k in entries
                    if k not in known
                ]
            elif p.get("name") not in known:
                problems.append(f"{where}: <param name=\"{p.get('name')}\">: the node declares no such parameter")
    return problems
