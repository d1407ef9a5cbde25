"""The BoA edge algorithm of thesis 4.3.1 (steps 1-2) as a small class: its state is its fields
(:class:`.state.TraceState`), its protocols strategies (:mod:`.protocols`).

* Step 1: the first edge point along the positive direction of axis 2 from the centre.
* Step 2: a search arm of set radius from the last edge point; its angle is found by Algorithm 1, rotating
  clockwise after an unstable point and counterclockwise after a stable one, so the edge is traced clockwise
  with the basin on the right of the path. The "relative angular error" ``resolution`` is the half-width of the
  final angle bracket in radians, so every edge point lies within resolution x arm of the edge (the radial first
  point is located to the same distance). Algorithm 1's first angular offset is twice the last guess's error
  (at least 2 x resolution, at most pi/16).
* An arm that finds no edge, or one turning beyond a right angle, calls the protocols (reverse, band following);
  with still no edge at the finest arm, the arm is swept clockwise from the outside in pi/32 steps (the outermost
  edge), again with 1/2 and 1/4 of that arm, and then recovery and the filament cut are called. A step that
  crosses the path calls the loop break and backtracking. The arm doubles back after 2 clean steps.
* The edge closes when the path has gone round the centre and reaches the first point again.

The search runs in a plane scaled so that the first edge distances along +axis 2 and +axis 1 are 1: the two axes
of the walker's basin (rad and rad/s) differ in size by ~10x and one arm radius must fit both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import BasinSearchError
from .geometry import crosses_path, direction, segments_cross, wrap
from .oracle import CountingOracle, StableOracle
from .protocols import Act, Found, Protocol, make_protocols
from .result import EdgeResult
from .search import EdgeBracket, binary_edge_search, sweep_clockwise
from .settings import EdgeSettings
from .state import COARSEST_STEP, TraceState


def next_angle_guess(points: Sequence[np.ndarray], arm: float, previous_angle: float, max_points: int = 3) -> float:
    """The next-angle guess: the direction from the last edge point to the curve through the previous ones, one
    arm radius further.

    A straight line through two points; from three on, a circle arc: the path's curvature (its turn at a point
    over the mean of the two segments there) at the last ``max_points`` points, the smallest of them if they all
    turn the same way, else a straight line (a corner or a tongue's tip among them says nothing about the next
    turn). The thesis's polynomial "curve fit up to 20 points" extrapolates a circle worse the more points it
    fits (in arc length: 0.055 rad off with 20 points 0.08 apart on the unit circle), and its guesses after a
    tongue's corners were off by more than a radian. An unreasonable guess (turning > 90 degrees from
    ``previous_angle``, or not finite) falls back to ``previous_angle``.
    """
    pts = np.asarray(points[-(max_points + 2) :], dtype=float)
    if len(pts) < 2:
        return previous_angle
    d = np.diff(pts, axis=0)
    # math's hypot (CPython's own, correctly rounded) and atan2 (the C library's), not numpy's: numpy picks
    # SIMD kernels by CPU, and a last-bit difference here changes a 1e-4 trace's path after ~1000 evaluations
    length = np.array([math.hypot(dx, dy) for dx, dy in d])
    if np.any(length <= 0):
        return previous_angle
    heading = np.array([math.atan2(dy, dx) for dx, dy in d])
    guess = float(heading[-1])
    if len(pts) >= 3:
        turn = (np.diff(heading) + math.pi) % (2.0 * math.pi) - math.pi
        kappa = turn / (0.5 * (length[:-1] + length[1:]))
        if np.all(kappa > 0) or np.all(kappa < 0):
            guess += float(kappa[np.argmin(np.abs(kappa))]) * 0.5 * (length[-1] + arm)
    if not math.isfinite(guess):
        return previous_angle
    return guess if abs(wrap(guess - previous_angle)) < 0.5 * math.pi else previous_angle


def radial_edge(oracle: CountingOracle, ray: np.ndarray, settings: EdgeSettings) -> float:
    """Step 1: Algorithm 1 along a ray from the centre, to a relative error resolution x arm of the edge
    distance (in the scaled plane the first edge point is then as accurate as the arm's: resolution x arm)."""

    def at(r: float) -> bool:
        return oracle(r * ray)

    tol = settings.resolution * settings.arm_radius
    bracket = binary_edge_search(at, settings.first_step, settings.first_step * tol, max_step=1e6, max_evaluations=80)
    if bracket is None:
        raise BasinSearchError(f"no basin edge along {ray.tolist()} from the centre")
    s, u = bracket.stable, bracket.unstable
    while 0.5 * abs(u - s) > tol * max(s, 0.5 * u):
        mid = 0.5 * (s + u)
        if at(mid):
            s = mid
        else:
            u = mid
    return 0.5 * (s + u)


def arm_search(
    oracle: CountingOracle,
    p: np.ndarray,
    arm: float,
    guess: float,
    previous: float,
    first_step: float,
    settings: EdgeSettings,
) -> EdgeBracket | None:
    """Step 2's binary search in the arm angle (Algorithm 1 in angle) from ``guess``: an unstable guess turns the
    arm clockwise (towards the basin), a stable one counterclockwise, the offset doubling from ``first_step``
    until the kind changes, then bisection to +-resolution rad. None: no edge within ``max_turn`` of the
    previous line."""
    max_turn = math.radians(settings.max_turn_deg)

    def stable_at(angle: float) -> bool:
        return oracle(p + arm * direction(angle))

    guess_stable = stable_at(guess)
    bracket = binary_edge_search(
        stable_at,
        first_step if guess_stable else -first_step,
        settings.resolution,
        start=guess,
        start_is_stable=guess_stable,
        max_step=max_turn + abs(wrap(guess - previous)),
        max_evaluations=200,
    )
    if bracket is None or abs(wrap(bracket.edge - previous)) > max_turn:
        return None
    return bracket


@dataclass
class EdgeTracer(TraceState):
    """One trace of one edge: :meth:`trace` fills ``result``."""

    protocols: list[Protocol] = field(default_factory=list)
    first: np.ndarray = field(default_factory=lambda: np.zeros(2))  # the first edge point (scaled plane)

    def trace(self, scale: Sequence[float] | None) -> None:
        """Trace the edge into ``result`` (raises BasinSearchError when it cannot be closed)."""
        try:
            self._start(scale)
            while len(self.points) < self.settings.max_points:
                if any(protocol.before_step(self) for protocol in self.protocols):
                    continue
                if self._step():
                    self.result.message = "closed"
                    return
            raise BasinSearchError(f"{self.settings.max_points} edge points without closing the edge")
        finally:
            self._finish()

    def _start(self, scale: Sequence[float] | None) -> None:
        oracle = self.oracle
        if not oracle(np.zeros(2)):
            raise BasinSearchError("the centre (the attractor's own state) is not stable: no basin to trace")
        up = np.array([0.0, 1.0])
        if scale is None:
            oracle.scale = np.ones(2)
            r2 = radial_edge(oracle, up, self.settings)
            r1 = radial_edge(oracle, np.array([1.0, 0.0]), self.settings)
            oracle.scale = np.array([r1, r2])
            self.first = np.array([0.0, 1.0])  # the +axis 2 edge point, in the scaled plane
        else:
            oracle.scale = np.asarray(scale, dtype=float)
            self.first = radial_edge(oracle, up, self.settings) * up
        self.points.append(self.first)
        self.arm = self.arm0

    def _finish(self) -> None:
        if not self.points:
            return
        result = self.result
        result.edge = self.oracle.centre + self.oracle.scale * np.array(self.points)

        # a cut or band crossing whose point a later backtracking or recovery dropped is not part of the edge
        def kept(point: list[float]) -> bool:
            return bool(np.any(np.all(np.isclose(result.edge, point, rtol=0.0, atol=1e-15), axis=1)))

        result.cuts = [c for c in result.cuts if kept(c[1])]
        result.band_crossings = [c for c in result.band_crossings if kept(c[1])]

    def _lost_edge(self, bracket: EdgeBracket | None) -> Found | None:
        """No edge within the obtuse angle, or one turning beyond it: the protocols, then the finest arm's sweeps.
        None: search the step again; else the next point (the turn taken at the finest arm)."""
        if any(protocol.refine(self, bracket) for protocol in self.protocols):
            return None
        if bracket is None:
            bracket = next(
                (b for b in (protocol.find_lost(self) for protocol in self.protocols) if b is not None), None
            )
        if bracket is not None:
            return Found(bracket)
        self.result.sweep_events += 1
        # no edge on the finest arm's circle: the band or tip here is narrower than the circle's pi/32 steps or
        # lies inside it; the sweep again with 1/2 and 1/4 of that arm, the step taken at the arm that found it
        p = self.points[-1]
        for _ in range(3):
            bracket = sweep_clockwise(
                lambda a: self.oracle(p + self.arm * direction(a)),
                self.previous,
                math.pi / 32.0,
                self.settings.resolution,
            )
            if bracket is not None:
                return Found(bracket)
            self.arm *= 0.5
        for protocol in self.protocols:
            outcome = protocol.lost(self)
            if outcome is Act.RETRY:
                return None
            if isinstance(outcome, Found):
                return outcome
        raise BasinSearchError(
            f"edge lost at point {len(self.points)}: no edge in any direction "
            f"at arm radius {2.0 * self.arm:.3g} and above"
        )

    def _step(self) -> bool:
        """One step of the arm. True: the edge closed."""
        settings, points = self.settings, self.points
        p = points[-1]
        cut_arm = 0.0
        guess = next_angle_guess(points, self.arm, self.previous, settings.fit_points)
        bracket = arm_search(self.oracle, p, self.arm, guess, self.previous, self.step0, settings)
        if bracket is None or abs(wrap(bracket.edge - self.previous)) > math.radians(settings.sharp_turn_deg):
            found = self._lost_edge(bracket)
            if found is None:
                return False
            bracket, cut_arm = found.bracket, found.cut_arm
            p = points[-1]
        angle = bracket.edge
        # the next search starts with an offset matched to how far this guess was off (Algorithm 1 doubles it
        # back when that was too optimistic): few evaluations where the edge is smooth
        self.step0 = (
            COARSEST_STEP
            if cut_arm
            else min(COARSEST_STEP, max(2.0 * settings.resolution, 2.0 * abs(wrap(angle - guess))))
        )
        new = p + self.arm * direction(angle)
        if cut_arm:  # kept only if its point survives (see _finish)
            self.result.cuts.append((self.oracle.to_oracle_units(p), self.oracle.to_oracle_units(new), cut_arm))
        # closing: the path has gone round the centre and reaches the first point again
        step_winding = wrap(math.atan2(p[1], p[0]) - math.atan2(new[1], new[0]))
        if (
            not any(protocol.holds_open(self) for protocol in self.protocols)
            and (self.winding + step_winding > 1.5 * math.pi)
            and (
                math.hypot(*(new - self.first)) <= 1.5 * self.arm
                or (len(points) > 2 and segments_cross(p, new, points[0], points[1]))
            )
        ):
            points.append(new)
            self.result.closed = True
            return True
        if crosses_path(p, new, np.asarray(points[:-1])):
            key = (float(p[0]), float(p[1]), float(new[0]), float(new[1]))
            for protocol in self.protocols:
                act = protocol.crossing(self, new, key)
                if act is Act.RETRY:
                    return False
                if act is Act.TAKE:
                    break
        self.winding += step_winding
        points.append(new)
        turn, arm = wrap(angle - self.previous), self.arm
        self.previous = angle
        self.clean += 1
        self.since_backtrack += 1
        if self.clean >= 2 and self.arm < self.arm0:  # the edge is followed again: coarser steps back
            self.arm = min(self.arm0, self.arm * 2.0)
            self.clean = 0
        for protocol in self.protocols:
            protocol.stepped(self, turn, arm)
        return False


def find_edge(
    stable: StableOracle,
    centre: Sequence[float] | np.ndarray,
    settings: EdgeSettings = EdgeSettings(),
    scale: Sequence[float] | None = None,
) -> EdgeResult:
    """Trace the edge of the (non-riddled) basin around ``centre`` clockwise (thesis 4.3.1, steps 1-2).

    ``stable`` takes a point (axis 1, axis 2) and says whether it reaches the attractor. ``scale``: the
    plane's units; by default the first edge distances along +axis 2 and +axis 1 (found by Algorithm 1).
    An edge that cannot be closed is returned with ``closed`` False and the reason in ``message``.
    """
    c = np.asarray(centre, dtype=float)
    oracle = CountingOracle(stable, c, settings.max_evaluations, settings.wall_time_limit)
    result = EdgeResult(c, np.zeros((0, 2)), np.ones(2), 0, False)
    tracer = EdgeTracer(oracle, settings, result, protocols=make_protocols(settings))
    try:
        tracer.trace(scale)
    except BasinSearchError as exc:
        result.message = str(exc)
    result.evaluations = oracle.n
    result.stable_points = oracle.stable_points
    result.unstable_points = oracle.unstable_points
    result.scale = oracle.scale.copy()
    return result
