"""A period-2 saddle of the step map that bounds the basin: an early verdict next to the basin's edge.

Where the gait's slowest multiplier is real and negative (b/l = 16 %: mu = -0.834, a flip), trajectories next to
the basin's edge alternate about a period-2 orbit of the step map F on the Poincare section (the distances to the
cycle sit at 0.069 / 0.047 for 10-30 steps) before they leave it, to the gait or to a fall. That orbit is a
saddle of F^2: one multiplier lambda_u > 1 along the flip mode, the others inside the unit circle. Its stable
manifold is the basin's edge there, and the side of it a state lies on decides the state's fate.

The criterion, at each point P of the 2-cycle: e = d - P (the free section coordinates), v_u the unstable
eigenvector of DF^2(P) and w_u its left eigenvector (w_u . v_u = 1), so that e = c_u v_u + e_s with c_u = w_u . e
and e_s in DF^2's stable subspace. A state is decided when

    |e|_2 <= radius,   |c_u| >= floor   and   |c_u| >= cone x |e_s|_2:

it is then far enough off the stable manifold, compared with how far the linearisation can be off there, to
leave along the branch sign(c_u) of the unstable manifold; the two branches' fates are measured once (one goes
to the gait, the other falls). ``radius`` and ``cone`` are a measured margin, as for the contraction region
(:mod:`walker_analysis.stability.basin.poi`): probe states at several distances from P, in directions spread over the
section, are followed to their end, and the criterion is kept only where it predicted every probe (the cone
with a safety factor over the worst probe it got wrong). ``floor`` is measured too:
trajectories of the evaluation's own map started next to each saddle point give the largest two-step residual
|c_u(k+2) - lambda_u c_u(k)| (its integration error and the offset of its saddle from P, which is found at a
tighter tolerance: ~1e-6 at POI 2, b/l = 16 %); later residuals can move today's c_u by at most that /
(lambda_u - 1), and the floor is 5x that (1e-4 where no residual could be measured). A state closer to the
edge goes on until |c_u| has grown by lambda_u per two steps. (A fixed floor of 1e-4 makes states wait ~8 more
steps at 16 % for c_u to grow from 1e-5 to it.)

Two ways to the 2-cycle's first guess: on the cycle's flip mode (b/l = 16 %), or from
a trajectory that waits next to the edge, |d_k - d_(k-2)| small while |d_k - d_(k-1)| is not (b/l = 45-50 %:
a limping gait about 1.08 from the cycle, where the cycle's slowest mode is not a flip). A state carries its
support label (the walker's: the double-support flag at the crossing), since the map from a section state
depends on it and the limping orbit's two points have different ones; a point's verdict applies only at a
crossing with its label.

Pure numerics: the walker enters only through the step map and the fate it is given (``SectionMap``, ``Fate``);
the support label is opaque here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

# A support label is the caller's (the walker's: its double-support flag), handed back to its callbacks: Any, so
# that a callback may take its own label type.
#: (d (the free section coordinates, a deviation from the cycle), steps, rtol (None: the evaluation's), support
#: label of d) -> [(deviation, support label)] at the next ``steps`` crossings (fewer when the walker fell or
#: stopped crossing)
SectionMap = Callable[[np.ndarray, int, "float | None", Any], list]
#: (d, support label) -> (stable, steps to the verdict), judged as the evaluation judges it (early decisions included)
Fate = Callable[[np.ndarray, Any], "tuple[bool, int]"]
#: a state on the section: (d, its support label)
Seed = tuple[np.ndarray, Any]


@dataclass(frozen=True)
class SaddlePoint:
    """One point P of the 2-cycle with the unstable eigenvector of DF^2(P)."""

    point: np.ndarray  # (n,) free-coordinate deviation of P from the cycle
    unstable: np.ndarray  # v_u, unit eigenvector of DF^2(P) for lambda_u
    left: np.ndarray  # w_u, the left eigenvector with w_u . v_u = 1 (c_u = w_u . e)
    stable_sign: float  # sign of c_u on the side whose states go to the gait
    support: Hashable = None  # the support label of P (a crossing with another label is not near P)

    def coordinates(self, d: np.ndarray) -> tuple[float, float, float]:
        """(|e|_2, c_u, |c_s|_2) of d: e = d - P = c_u v_u + e_s, e_s in DF^2's stable subspace."""
        e = d - self.point
        cu = float(self.left @ e)
        return float(np.linalg.norm(e)), cu, float(np.linalg.norm(e - cu * self.unstable))


@dataclass(frozen=True)
class SaddleRegion:
    """The period-2 saddle's neighbourhoods and the measured margin of the side-of-the-edge verdict."""

    points: tuple[SaddlePoint, SaddlePoint]
    multiplier: float  # lambda_u of F^2 (the smaller of the two points' estimates: the slower exit)
    radius: float  # |e|_2 up to which the verdict holds
    cone: float  # |c_u| >= cone |c_s|_2
    floor: float  # |c_u| >= floor
    branch_steps: int  # steps the gait's branch took from the saddle to its verdict
    probes: int  # probe states followed to their end
    wrong: int  # probes inside radius the criterion got wrong (all with |c_u| < cone |c_s|)
    noise: float = math.nan  # the largest measured two-step residual in c_u (:func:`two_step_residual`)

    def verdict(self, d: np.ndarray, support: Hashable = None) -> bool | None:
        """True: goes to the gait; False: falls; None: not decided here. ``d``: free-coordinate deviation,
        ``support``: its support label."""
        for sp in self.points:
            if sp.support != support:
                continue
            size, cu, cs = sp.coordinates(d)
            if size <= self.radius and abs(cu) >= self.floor and abs(cu) >= self.cone * cs:
                return (cu * sp.stable_sign) > 0.0
        return None

    def steps_to_leave(self, d: np.ndarray, support: Hashable = None) -> int:
        """An upper bound on the steps from ``d`` until it has left the radius along its branch (2 per lambda_u)."""
        cu = max(self.floor, min(abs(sp.coordinates(d)[1]) for sp in self.points if sp.support == support))
        return 2 * int(math.ceil(math.log(max(1.0, self.radius / cu)) / math.log(self.multiplier))) + 2

    def to_dict(self) -> dict[str, Any]:
        out = {
            "multiplier": float(self.multiplier),
            "radius": float(self.radius),
            "cone": float(self.cone),
            "floor": float(self.floor),
            "noise": float(self.noise),
            "branch_steps": self.branch_steps,
            "probes": self.probes,
            "wrong": self.wrong,
            "distance_from_cycle": [float(np.linalg.norm(sp.point)) for sp in self.points],
        }
        if any(sp.support != self.points[0].support for sp in self.points):
            out["supports"] = [str(sp.support) for sp in self.points]
        return out


def _two_steps(section_map: SectionMap, d: np.ndarray, rtol: float | None, support: Hashable) -> np.ndarray | None:
    """F^2(d), or None when the walker fell, stopped crossing or came back with another support label (F^2
    is then another branch of the map)."""
    out = section_map(d, 2, rtol, support)
    return out[1][0] if len(out) == 2 and out[1][1] == support else None


#: the Newton iteration's integration tolerance and difference step: central differences of 1e-5 need
#: integration errors well below 1e-5 x the derivatives (as for the cycle's own Jacobian)
TIGHT_RTOL = 1e-9
FD_STEP = 1e-5
#: the floor where no two-step residual could be measured
UNMEASURED_FLOOR = 1e-4


def central_jacobian(func: Callable[[np.ndarray], np.ndarray | None], x: np.ndarray, step: float) -> np.ndarray | None:
    """d func / dx by central differences of size ``step``; None when ``func`` has no value at a shifted point."""
    n = len(x)
    columns = []
    for i in range(n):
        shift = np.zeros(n)
        shift[i] = step
        plus, minus = func(x + shift), func(x - shift)
        if plus is None or minus is None:
            return None
        columns.append((plus - minus) / (2.0 * step))
    return np.array(columns).T


def _jacobian(
    section_map: SectionMap, d: np.ndarray, fd_step: float, rtol: float, support: Hashable
) -> np.ndarray | None:
    """DF^2(d)."""
    return central_jacobian(lambda x: _two_steps(section_map, x, rtol, support), d, fd_step)


def find_two_cycle(
    section_map: SectionMap,
    seed: np.ndarray,
    support: Hashable = None,
    *,
    rtol: float = TIGHT_RTOL,
    fd_step: float = FD_STEP,
    iterations: int = 8,
    tolerance: float = 1e-8,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Newton's method on F^2(d) - d from ``seed`` (support label ``support``): (P, DF^2(P)), or None when it
    does not converge."""
    d = np.array(seed, dtype=float)
    for _ in range(iterations):
        image = _two_steps(section_map, d, rtol, support)
        jac = _jacobian(section_map, d, fd_step, rtol, support)
        if image is None or jac is None:
            return None
        residual = image - d
        if float(np.max(np.abs(residual))) < tolerance:
            return d, jac
        try:
            d = d - np.linalg.solve(jac - np.eye(len(d)), residual)
        except np.linalg.LinAlgError:
            return None
    return None


def _unstable_mode(jac: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(v_u, w_u, lambda_u) when DF^2 is a saddle with one real multiplier above 1, the others inside the unit
    circle; else None."""
    mu, modes = np.linalg.eig(jac)
    order = np.argsort(-np.abs(mu))
    u = int(order[0])
    if abs(mu[u].imag) > 1e-9 or not mu[u].real > 1.0 or not np.abs(mu[order[1]]) < 1.0:
        return None
    if np.linalg.cond(modes) > 1e8:
        return None
    v = modes[:, u].real / float(np.linalg.norm(modes[:, u].real))
    w = np.linalg.inv(modes)[u]
    w = (w / (w @ v)).real
    return v, w, float(mu[u].real)


def seeds_along_mode(
    section_map: SectionMap,
    mode: np.ndarray,
    support: Hashable = None,
    sizes: Sequence[float] = tuple(np.geomspace(5e-3, 0.5, 28)),
) -> list[Seed]:
    """First guesses of the 2-cycle on the flip mode, one per side: the smallest size s at which the 2-step map
    no longer shrinks s v (|F^2(s v)| >= s; mu^2 < 1 near the cycle), linearly interpolated. Near the 2-cycle
    the map's image has left the mode's line (the section's nonlinearity), so the norm is compared, not the
    mode's coordinate."""
    seeds = []
    for sign in (1.0, -1.0):
        previous = None
        for s in sizes:
            d = sign * s * mode
            image = _two_steps(section_map, d, None, support)
            if image is None:
                break
            ratio = float(np.linalg.norm(image)) / s
            if ratio >= 1.0:
                if previous is None:
                    seeds.append((d, support))
                else:
                    s0, r0 = previous
                    seeds.append((sign * (s0 + (1.0 - r0) * (s - s0) / (ratio - r0)) * mode, support))
                break
            previous = (s, ratio)
    return seeds


def seed_from_crossings(crossings: Sequence[Seed], *, separation: float = 100.0, closest: float = 0.05) -> Seed | None:
    """A first guess of a period-2 orbit from the crossings [(d, support label)] of a trajectory that waits
    next to it: the crossing k with the smallest |d_k - d_(k-2)|_inf among those with the support label of
    k - 2, at most ``closest`` and below |d_k - d_(k-1)|_inf / ``separation`` (two distinct points, not the
    cycle itself); None when the trajectory does not wait at a 2-cycle."""
    best, best_gap = None, math.inf
    for k in range(2, len(crossings)):
        (d, label), (d1, _), (d2, label2) = crossings[k], crossings[k - 1], crossings[k - 2]
        if label != label2:
            continue
        gap = float(np.max(np.abs(d - d2)))
        if gap < best_gap and gap <= closest and gap * separation <= float(np.max(np.abs(d - d1))):
            best, best_gap = (np.array(d, dtype=float), label), gap
    return best


def saddle_region(
    section_map: SectionMap,
    fate: Fate,
    seeds: Sequence[Seed],
    *,
    branch_size: float = 1e-3,
    radii: Sequence[float] = tuple(np.geomspace(2e-3, 4e-2, 6)),
    directions: int = 16,
    safety: float = 2.0,
    max_cone: float = 4.0,
    floor: float | None = None,
    noise_safety: float = 5.0,
    seed: int = 20261217,
) -> SaddleRegion | None:
    """Find the period-2 saddle from the first of ``seeds`` [(d, support label)] (:func:`seeds_along_mode`,
    :func:`seed_from_crossings`) that Newton's method takes to a 2-cycle, its two branches' fates and the
    measured margin; None where there is no such saddle or its branches do not split into the gait and a fall.
    ``floor``: the smallest |c_u| decided; None: measured (:func:`measured_floor`, ``noise_safety``)."""
    found = None
    for guess, support in seeds:
        found = find_two_cycle(section_map, guess, support)
        if found is not None:
            break
    if found is None:
        return None
    p0, jac0 = found
    s0 = support
    image = section_map(p0, 1, TIGHT_RTOL, s0)
    if len(image) != 1:
        return None
    p1, s1 = image[0]
    jac1 = _jacobian(section_map, p1, FD_STEP, TIGHT_RTOL, s1)
    if jac1 is None:
        return None
    points = []
    lam = math.inf
    branch_steps = 0
    for p, jac, label in ((p0, jac0, s0), (p1, jac1, s1)):
        mode_u = _unstable_mode(jac)
        if mode_u is None:
            return None
        v, w, lam_p = mode_u
        lam = min(lam, lam_p)
        plus, minus = fate(p + branch_size * v, label), fate(p - branch_size * v, label)
        if plus[0] == minus[0]:
            return None  # both branches to the gait or both falling: not the basin's edge
        branch_steps = max(branch_steps, plus[1] if plus[0] else minus[1])
        points.append(SaddlePoint(p, v, w, 1.0 if plus[0] else -1.0, label))
    noise = two_step_residual(section_map, points, lam, np.random.default_rng(seed + 1))
    if floor is None:
        floor = measured_floor(noise, lam, noise_safety) if math.isfinite(noise) else UNMEASURED_FLOOR
    # the measured margin: probes at each radius in directions spread over the section
    rng = np.random.default_rng(seed)
    records = []  # (|e|, |c_u| / |c_s|, |c_u|, predicted right)
    for sp in points:
        for r in radii:
            for _ in range(directions):
                e = rng.standard_normal(len(sp.point))
                d = sp.point + e * (r / float(np.linalg.norm(e)))
                size, cu, cs = sp.coordinates(d)
                stable, _ = fate(d, sp.support)
                records.append((size, abs(cu) / max(cs, 1e-300), abs(cu), stable == ((cu * sp.stable_sign) > 0.0)))
    # the radius stays within half the 2-cycle's distance from the cycle: a larger ball reaches towards the
    # cycle itself, where the basin's edge is no longer this saddle's stable manifold and random probes in the
    # 8 free coordinates rarely land on what the trajectories meet (POI 1 at b/l = 16 %, 2-cycle 0.0099 from the
    # cycle: at radius 0.04 the rule called 66 of 300 trace points stable that fall, decided at |e| >= 0.019)
    reach = 0.5 * min(float(np.linalg.norm(sp.point)) for sp in points)
    radius, cone, wrong = 0.0, 1.0, 0
    for r in (r for r in radii if r <= reach):
        bad = [q for size, q, cu, right in records if size <= r * (1.0 + 1e-9) and not right and cu >= floor]
        need = max([1.0] + [safety * q for q in bad])
        if need > max_cone:
            break
        radius, cone, wrong = r, need, len(bad)
    if radius == 0.0:
        return None
    return SaddleRegion((points[0], points[1]), lam, radius, cone, floor, branch_steps, len(records), wrong, noise)


def two_step_residual(
    section_map: SectionMap,
    points: Sequence[SaddlePoint],
    multiplier: float,
    rng: np.random.Generator,
    *,
    starts: int = 16,
    size: float = 1e-5,
    crossings: int = 12,
    linear: float = 1e-4,
) -> float:
    """The largest |c_u(k+2) - lambda_u c_u(k)| over trajectories of the evaluation's map (its rtol) started
    ``size`` from each saddle point in random directions, at consecutive returns to the same point within
    ``linear`` of it: the integration error per two steps in the unstable coordinate, plus the offset of the
    evaluation's saddle from P (found at TIGHT_RTOL). ``linear`` keeps the map's own curvature out: the residual
    also grows as kappa c_u^2 (at POI 1, b/l = 16 %, whose 2-cycle is 0.01 from the cycle: 1e-7 at c_u = 1e-5,
    4e-5 at 5e-4), which moves c_u along its branch, not across the edge. NaN when no pair of returns lay within
    ``linear``."""
    worst, pairs = 0.0, 0
    n = len(points[0].point)
    for sp in points:
        for _ in range(starts):
            e = rng.standard_normal(n)
            d0 = sp.point + e * (size / float(np.linalg.norm(e)))
            track = list(section_map(d0, crossings, None, sp.support))  # (not d0: a built state, not a crossing)
            for (a, label), (b, label2) in zip(track, track[2:]):
                for q in points:
                    if q.support != label or label2 != label:
                        continue
                    ea, eb = a - q.point, b - q.point
                    if float(np.linalg.norm(ea)) <= linear and float(np.linalg.norm(eb)) <= linear:
                        worst = max(worst, abs(float(q.left @ eb) - multiplier * float(q.left @ ea)))
                        pairs += 1
    return worst if pairs else math.nan


def measured_floor(residual: float, multiplier: float, safety: float = 5.0, least: float = 1e-9) -> float:
    """The smallest |c_u| whose sign is the fate's: later residuals n_j (|n_j| <= ``residual``) add up to at most
    sum_j residual / lambda_u^(j+1) = residual / (lambda_u - 1) in today's unstable coordinate, so a state with
    |c_u| above that leaves on the side its sign says; ``safety`` on it (the residual is a sampled maximum)."""
    return max(least, safety * residual / (multiplier - 1.0))
