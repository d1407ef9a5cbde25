"""The selection file: a reproducible override of the automatic selection (the thesis prompted the user, 3.6
steps 4-6; here the answers are a YAML/JSON file given with ``--selection``).

::

    # selection.yaml -- keys are trial labels (metadata trial_label) or bag directory names
    "L#4":
      runs: [[2.2, 10.3], [11.3, 17.0]]   # replace the automatic runs (s from the trial start)
      exclude_runs: [2]                    # or drop automatic runs by number (1-based)
      trim: {1: [3, 2]}                    # run -> steps dropped at the start and the end (instead of the rule)
      trim_all: [3, 3]                     # the same for every run

``walker-postprocess process ... --out DIR`` writes ``DIR/selection.yaml`` with the automatic choice of every
trial in this format (runs and the steps the settling rule dropped): edit it and pass it back.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import PostprocessError


class SelectionError(PostprocessError, ValueError):
    pass


@dataclass
class TrialSelection:
    runs: list[tuple[float, float]] | None = None  # s; None: automatic
    exclude_runs: list[int] = field(default_factory=list)  # 1-based run numbers
    trim: dict[int, tuple[int, int]] = field(default_factory=dict)
    trim_all: tuple[int, int] | None = None

    def trim_for(self, run_number: int) -> tuple[int, int] | None:
        return self.trim.get(run_number, self.trim_all)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.runs is not None:
            out["runs"] = [[round(a, 3), round(b, 3)] for a, b in self.runs]
        if self.exclude_runs:
            out["exclude_runs"] = list(self.exclude_runs)
        if self.trim:
            out["trim"] = {k: list(v) for k, v in sorted(self.trim.items())}
        if self.trim_all is not None:
            out["trim_all"] = list(self.trim_all)
        return out


def _pair(value: Any, what: str, cast: type) -> tuple:
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise SelectionError(f"{what}: expected a pair [a, b], got {value!r}")
    try:
        a, b = cast(value[0]), cast(value[1])
    except (TypeError, ValueError):
        raise SelectionError(f"{what}: expected numbers, got {value!r}") from None
    return a, b


def parse_trial_selection(data: Mapping[str, Any], trial: str) -> TrialSelection:
    if not isinstance(data, Mapping):
        raise SelectionError(f"selection of {trial}: expected a mapping, got {data!r}")
    unknown = set(data) - {"runs", "exclude_runs", "trim", "trim_all"}
    if unknown:
        raise SelectionError(
            f"selection of {trial}: unknown key(s) {', '.join(sorted(map(str, unknown)))} "
            "(known: runs, exclude_runs, trim, trim_all)"
        )
    sel = TrialSelection()
    if data.get("runs") is not None:
        sel.runs = []
        for k, r in enumerate(data["runs"]):
            a, b = _pair(r, f"selection of {trial}: runs[{k}]", float)
            if not b > a:
                raise SelectionError(f"selection of {trial}: runs[{k}] = {r!r}: the end must be after the start")
            sel.runs.append((a, b))
    for n in data.get("exclude_runs") or []:
        if not isinstance(n, int) or n < 1:
            raise SelectionError(f"selection of {trial}: exclude_runs: run numbers are integers >= 1, got {n!r}")
        sel.exclude_runs.append(n)
    for n, v in (data.get("trim") or {}).items():
        try:
            key = int(n)
        except (TypeError, ValueError):
            raise SelectionError(f"selection of {trial}: trim: run number {n!r} is not an integer") from None
        a, b = _pair(v, f"selection of {trial}: trim[{n}]", int)
        if a < 0 or b < 0:
            raise SelectionError(f"selection of {trial}: trim[{n}]: steps dropped must be >= 0")
        sel.trim[key] = (a, b)
    if data.get("trim_all") is not None:
        sel.trim_all = _pair(data["trim_all"], f"selection of {trial}: trim_all", int)
    return sel


def load_selection(path: Path | str) -> dict[str, TrialSelection]:
    """trial key -> selection, from a YAML/JSON file (SelectionError on a bad file)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SelectionError(f"selection file {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise SelectionError(f"selection file {path}: not YAML/JSON ({exc})") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise SelectionError(f"selection file {path}: expected a mapping of trial -> selection")
    return {str(k): parse_trial_selection(v or {}, str(k)) for k, v in data.items()}


def save_selection(path: Path | str, selections: Mapping[str, TrialSelection]) -> None:
    header = (
        "# walker-postprocess selection file (see walker_analysis/postprocess/README.md).\n"
        "# runs: [start, end] s; trim: run -> [steps dropped at the start, at the end]\n"
    )
    body = yaml.safe_dump({k: v.to_dict() for k, v in selections.items()}, sort_keys=False, default_flow_style=None)
    Path(path).write_text(header + body, encoding="utf-8")
