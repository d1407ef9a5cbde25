"""Asking the simulator for the parameters that describe a simulated trial (ROS-free; the recorder node sends
the requests through rclpy's GetParameters client and hands the answers back).

GetParameters answers nothing at all when one of the names is unset, so the always-set parameters go in one
request and the optional ones (``initial_state``, the ``walker.*`` overrides) one by one; a group that comes
back short is asked again name by name. Requests sent right after discovery, or to a busy simulator, can go
unanswered: unanswered names are asked again (``max_tries`` tries, ``retry_s`` apart); what comes back is
applied as it comes (:meth:`SimParameterQuery.poll`).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from typing import Any

#: the simulator parameters that are always set (one request)
SIM_PARAMETERS = (
    "params",
    "model",
    "impact_variant",
    "initial_state",
    "sample_rate",
    "real_time",
    "rate_factor",
    "duration",
    "seed",
    "publish_ground_truth",
    "encoder_counts_per_rev",
    "accel_noise_std",
    "accel_range_g",
    "accel_mount_distance",
    "inclinometer_noise_std_deg",
    "heel_strike_timeout",
)

#: send(names, done): ask for ``names``; ``done(values)`` later with the answer's values (None: no answer)
Send = Callable[[list[str], Callable[["list[Any] | None"], None]], None]


def optional_parameters() -> list[str]:
    """Parameters the simulator may leave unset: its initial state and the walker.* overrides."""
    from walker_sim.params import ARRAY_FIELDS

    return ["initial_state"] + [f"walker.{n}" for n in ARRAY_FIELDS]


class SimParameterQuery:
    def __init__(
        self,
        send: Send,
        *,
        names: Sequence[str] = SIM_PARAMETERS,
        optional: Sequence[str] | None = None,
        retry_s: float = 3.0,
        max_tries: int = 10,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.send = send
        self.optional = list(optional_parameters() if optional is None else optional)
        self.names = [n for n in names if n not in self.optional] + self.optional
        self.retry_s = retry_s
        self.max_tries = max_tries
        self.clock = clock
        self.restart()

    def restart(self) -> None:
        """A new trial (started / reset event): ask everything again."""
        self.tries = 0
        self.asked = False
        self.answered: dict[str, Any] = {}  # name -> value (None: unset on the simulator)
        self.applied = 0
        self.single: set[str] = set()  # names to ask one by one
        self._query: dict[str, Any] | None = None

    def ask(self) -> None:
        """Send the requests for the names not answered yet."""
        wanted = [n for n in self.names if n not in self.answered]
        if not wanted:
            return
        group = [n for n in wanted if n not in self.optional and n not in self.single]
        requests = ([group] if group else []) + [[n] for n in wanted if n not in group]
        query: dict[str, Any] = {"asked_at": self.clock(), "pending": len(requests), "new": 0}
        self._query = query
        self.asked = True
        self.tries += 1

        def done(names: list[str], values: list[Any] | None) -> None:
            query["pending"] -= 1
            if values is None:
                return
            if len(values) == len(names):
                for name, value in zip(names, values):
                    self.answered[name] = value
                    query["new"] += 1
            elif len(names) == 1:
                self.answered[names[0]] = None  # unset on the simulator
            else:
                self.single.update(names)  # one of them unset: ask one by one

        for names in requests:
            self.send(names, functools.partial(done, names))

    def poll(self) -> dict[str, Any] | None:
        """(periodically) The answers so far when more came in since the last poll (to apply), else None; after
        ``retry_s`` the unanswered names are due again (``asked`` goes back to False)."""
        known = sum(v is not None for v in self.answered.values())
        changed = None
        if known != self.applied:
            self.applied = known
            changed = dict(self.answered)
        query = self._query
        if query is None or (query["pending"] and self.clock() - query["asked_at"] < self.retry_s):
            return changed
        self._query = None
        if query["pending"] and self.tries < self.max_tries:
            self.asked = False  # ask the rest again (late answers still count)
        return changed
