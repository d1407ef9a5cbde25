"""What ``walker-bag repair`` left out of a bag: one :class:`LostSpan` per damaged span, and the bag's record of
them (custom_data ``walker_repair``, JSON), so that a repaired bag never reads as undamaged with 0 lost.

The record::

    {"from": "a damaged bag", "repairs": 2, "messages_lost": 412 | null,
     "spans": [{"text", "where", "cause", "count", "topics", "from_ns", "to_ns", "times"}, ...]}

``messages_lost`` is null when some span's count is unknown; ``spans`` lists every repair's spans, oldest first.
A span's ``topics`` ({topic: messages}) may add up to less than its ``count``: the rest are messages whose
topic cannot be read any more. ``times``: ``exact`` (``from_ns``/``to_ns``: the first and last lost message's
bag time) or ``bounds`` (the bag times of the messages written right before and right after the span; ``to_ns``
null: the span runs to the end of the file). A recorder writes in arrival order, so with header stamps a lost
message's own time may lie a little outside its bounds.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class LostSpan:
    where: str  # the file and the byte or row range, e.g. "bag.mcap: bytes 120..4500 skipped"
    cause: str  # why it was left out
    count: int | None  # messages lost (None: not known)
    topics: dict[str, int] = field(default_factory=dict)  # topic -> messages lost, as far as known
    from_ns: int | None = None  # bag time, ns (see the module docstring, ``times``)
    to_ns: int | None = None
    times: str = "exact"  # "exact" | "bounds"

    def text(self) -> str:
        """One line: where, why, how many of which topics, when."""
        per = [f"{t} {n}" for t, n in sorted(self.topics.items()) if n]
        rest = (self.count or 0) - sum(self.topics.values())
        if self.count is not None and rest > 0 and per:
            per.append(f"{rest} of an unknown topic")
        if self.count is None:
            what = "an unknown number of messages" + (f" (at least {', '.join(per)})" if per else "")
        else:
            what = f"{self.count} messages" + (f" ({', '.join(per)})" if per else " (topics unknown)" if rest else "")
        return f"{self.where} ({self.cause}): lost {what}{self._when()}"

    def _when(self) -> str:
        a, b = self.from_ns, self.to_ns
        if self.times == "exact" and a is not None and b is not None:
            return f" logged {a} .. {b} ns ({(b - a) * 1e-9:.3f} s)"
        if a is not None and b is not None:
            return f" written between the messages logged at {a} and {b} ns ({(b - a) * 1e-9:.3f} s)"
        if a is not None:
            return f" written after the message logged at {a} ns"
        if b is not None:
            return f" written before the message logged at {b} ns"
        return ""

    def to_dict(self) -> dict[str, Any]:
        return {"text": self.text(), **asdict(self)}


def total_lost(spans: list[LostSpan]) -> int | None:
    """Messages lost in ``spans`` (None: some span's count is unknown)."""
    counts = [s.count for s in spans]
    return None if any(c is None for c in counts) else sum(c or 0 for c in counts)


def span_text(span: Any) -> str:
    """The line of a recorded span (a dict with its ``text``, or a line of text)."""
    return str(span.get("text", span)) if isinstance(span, dict) else str(span)


def merged_record(previous: str | None, spans: list[LostSpan]) -> str:
    """The record (JSON) of the earlier repairs (``previous``, the bag's custom_data value) and this one's spans."""
    try:
        record = json.loads(previous) if previous else {}
    except ValueError:
        record = {}
    if not isinstance(record, dict):
        record = {}
    before = record.get("messages_lost", 0) if record else 0
    now = total_lost(spans)
    total = None if before is None or now is None else int(before) + now
    return json.dumps(
        {
            "from": "a damaged bag",
            "repairs": int(record.get("repairs", 0)) + 1,
            "messages_lost": total,
            "spans": list(record.get("spans") or []) + [s.to_dict() for s in spans],
        },
        sort_keys=True,
    )
