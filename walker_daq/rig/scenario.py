"""The emulated rig's scenario language: what the walker does (phases ``walk``, ``stand``, ``locked`` with
durations, :func:`parse_scenario`) and what goes wrong when (a fault schedule, :func:`parse_faults`: board
absent, unplugged at t for d seconds, a task overflow at t, a channel stuck from t).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

# --- scenario and faults -------------------------------------------------------------------------
PHASE_KINDS = ("walk", "stand", "locked")


@dataclass(frozen=True)
class Phase:
    kind: str  # walk, stand (double support, legs at +-alpha/2), locked (feet together)
    duration: float  # s (inf for the last phase)


def parse_scenario(text: str) -> list[Phase]:
    """``"locked:1.0,stand:20,walk"``: phases with durations in s; the last one may omit it (lasts forever)."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError("empty scenario: give e.g. 'walk' or 'locked:1,stand:20,walk'")
    phases = []
    items = [t.strip() for t in text.split(",")]
    for n, item in enumerate(items):
        kind, _, dur = item.partition(":")
        kind = kind.strip()
        if kind not in PHASE_KINDS:
            raise ValueError(f"scenario phase {item!r}: kind must be one of {', '.join(PHASE_KINDS)}")
        if dur.strip():
            try:
                duration = float(dur)
            except ValueError:
                raise ValueError(f"scenario phase {item!r}: duration must be a number of seconds") from None
            if not duration > 0:
                raise ValueError(f"scenario phase {item!r}: duration must be > 0 s")
        elif n == len(items) - 1:
            duration = math.inf
        else:
            raise ValueError(f"scenario phase {item!r}: only the last phase may omit its duration")
        phases.append(Phase(kind, duration))
    return phases


@dataclass
class Faults:
    """Fault schedule of the rig, in rig-clock seconds."""

    absent_until: float = 0.0  # open() fails with BOARD_NOT_FOUND before this (inf: never found)
    unplug_at: float = math.inf  # the board disappears at this time ...
    unplug_for: float = math.inf  # ... for this long (inf: for good)
    overflow_at: list[float] = field(default_factory=list)  # a running task's buffer overflows at these times
    stuck_encoder: dict[int, float] = field(default_factory=dict)  # channel -> from time
    stuck_analog: dict[int, tuple[float, float]] = field(default_factory=dict)  # channel -> (from, volts)
    stuck_digital: dict[int, tuple[float, int]] = field(default_factory=dict)  # channel -> (from, level)

    def unplugged(self, t: float) -> bool:
        return self.unplug_at <= t < self.unplug_at + self.unplug_for


_NUMBER = r"-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FAULT_RE = re.compile(
    rf"^(?P<kind>[a-z_]+)(?::(?P<channel>\d+)(?:=(?P<value>{_NUMBER}))?)?"
    rf"(?:@(?P<at>{_NUMBER}))?(?:\+(?P<duration>{_NUMBER}))?$"
)
FAULT_KINDS = ("absent", "unplug", "overflow", "stuck_encoder", "stuck_analog", "stuck_digital")


def parse_faults(tokens: Sequence[str]) -> Faults:
    """Fault schedule from tokens (times in rig seconds):

    ``absent`` (never found), ``absent+1.5`` (found after 1.5 s), ``unplug@2.0+0.5`` (unplugged at 2.0 s
    for 0.5 s; without ``+d`` for good), ``overflow@1.5``, ``stuck_encoder:1@1.0`` (counter frozen),
    ``stuck_analog:2=10@1.0`` (input at 10 V, the default), ``stuck_digital:0=1@1.0`` (level, default 0).
    """
    f = Faults()
    for raw in tokens:
        token = str(raw).strip()
        if not token:
            continue
        m = _FAULT_RE.match(token)
        if m is None or m["kind"] not in FAULT_KINDS:
            raise ValueError(
                f"fault {token!r}: not one of absent[+d], unplug@t[+d], overflow@t, "
                "stuck_encoder:c@t, stuck_analog:c[=volts]@t, stuck_digital:c[=level]@t"
            )
        kind = m["kind"]
        needs_channel = kind.startswith("stuck_")
        if needs_channel != (m["channel"] is not None):
            raise ValueError(f"fault {token!r}: {'needs' if needs_channel else 'takes no'} ':<channel>'")
        if (kind != "absent") != (m["at"] is not None):
            raise ValueError(f"fault {token!r}: {'takes no' if kind == 'absent' else 'needs'} '@<time in s>'")
        if m["duration"] is not None and kind not in ("absent", "unplug"):
            raise ValueError(f"fault {token!r}: only absent and unplug take '+<duration in s>'")
        if m["value"] is not None and kind not in ("stuck_analog", "stuck_digital"):
            raise ValueError(f"fault {token!r}: only stuck_analog and stuck_digital take '=<value>'")
        try:
            at = float(m["at"]) if m["at"] is not None else 0.0
            duration = float(m["duration"]) if m["duration"] is not None else math.inf
            value = float(m["value"]) if m["value"] is not None else None
        except ValueError:
            raise ValueError(f"fault {token!r}: bad number") from None
        if kind == "absent":
            f.absent_until = duration
        elif kind == "unplug":
            f.unplug_at, f.unplug_for = at, duration
        elif kind == "overflow":
            f.overflow_at.append(at)
        elif kind == "stuck_encoder":
            f.stuck_encoder[int(m["channel"])] = at
        elif kind == "stuck_analog":
            f.stuck_analog[int(m["channel"])] = (at, 10.0 if value is None else value)
        else:
            if value not in (None, 0.0, 1.0):
                raise ValueError(f"fault {token!r}: a digital level is 0 or 1")
            f.stuck_digital[int(m["channel"])] = (at, int(value or 0))
    return f
