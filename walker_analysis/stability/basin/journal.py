"""A basin's verdicts as they are computed, so that an interrupted trace resumes where it stopped.

The edge tracer is deterministic given the oracle's answers: replaying the recorded verdicts in order brings a
new trace to exactly the point where the old one stopped, in a fraction of a second, and it goes on from there
with the real oracle. The journal (JSON lines) starts with the payload it belongs to; each further line is one
evaluation ``[angle, velocity, stable, outcome]`` (floats in full precision). A last line cut by the
interrupt is dropped.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..errors import WalkerStabilityError

FORMAT = "walker_basin_journal/1"


class JournalMismatch(WalkerStabilityError):
    """The journal belongs to another payload, or the trace asked for another point than it recorded."""


class CountingOracle(Protocol):
    """A plane oracle that counts its verdicts by outcome, as :class:`.poi.SectionOracle` does."""

    outcomes: Counter[str]

    def __call__(self, point: np.ndarray, /) -> bool: ...


@dataclass
class JournaledOracle:
    """``oracle(point)`` with every answer appended to ``path``; answers already there are replayed first.
    ``outcomes`` is the wrapped oracle's outcome counter (replayed verdicts count their recorded outcome)."""

    oracle: CountingOracle
    path: Path
    payload: Mapping[str, Any]
    outcomes: Any = None
    replayed: int = 0
    _recorded: list[list[Any]] = field(default_factory=list)
    _fh: Any = None

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.outcomes is None:
            self.outcomes = self.oracle.outcomes
        header = {"format": FORMAT, "payload": json.loads(json.dumps(self.payload, default=str))}
        if self.path.is_file():
            lines = self.path.read_text(encoding="utf-8").splitlines()
            try:
                first = json.loads(lines[0]) if lines else None
            except ValueError:
                first = None
            if first != header:
                raise JournalMismatch(
                    f"{self.path}: the journal belongs to another basin (payload or version "
                    "differ): remove it or give another --out"
                )
            for line in lines[1:]:
                try:
                    self._recorded.append(json.loads(line))
                except ValueError:
                    break  # the line the interrupt cut
            self._fh = open(self.path, "w", encoding="utf-8")
            self._fh.write(json.dumps(header) + "\n")
            for entry in self._recorded:
                self._fh.write(json.dumps(entry) + "\n")
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "w", encoding="utf-8")
            self._fh.write(json.dumps(header) + "\n")
        self._fh.flush()

    @property
    def recorded(self) -> int:
        return len(self._recorded)

    def __call__(self, point: np.ndarray) -> bool:
        if self.replayed < len(self._recorded):
            x, y, stable, outcome = self._recorded[self.replayed]
            if (x, y) != (float(point[0]), float(point[1])):
                raise JournalMismatch(
                    f"{self.path}: evaluation {self.replayed + 1} asks for ({float(point[0])!r}, "
                    f"{float(point[1])!r}), the journal has ({x!r}, {y!r}): the code changed "
                    "since it was written; remove it"
                )
            self.replayed += 1
            self.outcomes[outcome] += 1
            return bool(stable)
        before = dict(self.outcomes)
        stable = bool(self.oracle(point))
        changed = [k for k, v in self.outcomes.items() if v != before.get(k, 0)]
        self._fh.write(json.dumps([float(point[0]), float(point[1]), stable, changed[0] if changed else ""]) + "\n")
        self._fh.flush()
        return stable

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
