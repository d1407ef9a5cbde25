"""The basin study: one basin of the walker at one point of interest and CoM position (thesis 4.3, 5.5.2).

:func:`evaluate_basin` is the runner's evaluation (``walker-stability basin`` and ``sweep``): walk onto the gait,
sample the cycle on the POI's Poincare section (:mod:`.poi`) and trace the edge (:mod:`.tracer`) with every
protocol on. :func:`basin_payload` builds its JSON-able arguments; :func:`run_grid` is figure 5.8's check.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.params import WalkerParams, load_params, params_from_mapping

from ..continuation.follow import GaitCache
from . import poi as P
from .grid import grid_agreement, grid_search
from .journal import JournaledOracle
from .protocols import PROTOCOLS
from .result import EdgeResult
from .settings import EdgeSettings
from .tracer import find_edge

STUDY = "basin"
VERSION = 4  # the store's format: a payload holds every evaluation limit, and every protocol is on


def params_of(payload: Mapping[str, Any]) -> WalkerParams:
    """The walker the continuation starts from: ``payload["params"]``, a bundled name / YAML path or a mapping
    (the basin itself is at ``payload["com_distance"]``, see :func:`evaluate_basin`)."""
    spec = payload["params"]
    return params_from_mapping(spec, spec.get("name", "custom")) if isinstance(spec, Mapping) else load_params(spec)


def basin_payload(
    params: str | Mapping[str, Any],
    com_distance: float,
    poi: int,
    *,
    resolution: float = 1e-2,
    arm_radius: float = 0.15,
    max_evaluations: int = 25000,
    wall_time_limit: float = 1800.0,
    limits: P.EvaluationLimits | None = None,
    max_points: int = 6500,
) -> dict[str, Any]:
    """The JSON-able arguments of :func:`evaluate_basin` (limits: default P.EvaluationLimits()). The budget of
    25 000 evaluations and 6500 edge points fits POI 5 at b/l 16 %, a basin ~400 first edge distances long
    (5237 points and 21 189 evaluations)."""
    if limits is None:
        limits = P.EvaluationLimits()
    return {
        "params": params,
        "com_distance": float(com_distance),
        "poi": int(poi),
        "resolution": float(resolution),
        "arm_radius": float(arm_radius),
        "max_evaluations": int(max_evaluations),
        "wall_time_limit": float(wall_time_limit),
        "limits": dataclasses.asdict(limits),
        "max_points": int(max_points),
    }


def limits_of(payload: Mapping[str, Any]) -> P.EvaluationLimits:
    """The payload's evaluation limits."""
    return P.EvaluationLimits(**payload["limits"])


def edge_settings(payload: Mapping[str, Any], wall_time_limit: float) -> EdgeSettings:
    """The edge algorithm's settings of a payload: every protocol on (basin.PROTOCOLS)."""
    return EdgeSettings(
        resolution=float(payload["resolution"]),
        arm_radius=float(payload["arm_radius"]),
        max_evaluations=int(payload["max_evaluations"]),
        max_points=int(payload["max_points"]),
        wall_time_limit=wall_time_limit,
        protocols=tuple(PROTOCOLS),
    )


def evaluate_basin(payload: dict, journal: Path | None = None) -> dict:
    """One basin: walk onto the gait at ``com_distance`` (continuation from the parameter set's own b), sample
    the cycle on the POI's section and trace the edge. A walker with no gait, a section the gait does not
    cross, or an edge that is lost or runs out of evaluations/time is a typed outcome ("no_gait",
    "no_section", "edge_open" with the points found), never an exception. ``journal``: a file the verdicts are
    written to as they come and replayed from when it exists (:mod:`.journal`: an interrupted basin resumes
    where it stopped).
    """
    wall0 = time.perf_counter()
    base = params_of(payload)
    target = base.replace(com_distance=float(payload["com_distance"]))
    poi = P.point_of_interest(int(payload["poi"]))
    limits = limits_of(payload)
    head = {
        "poi": poi.index,
        "com_distance": target.com_distance,
        "com_fraction": target.com_distance / target.leg_length,
        "poi_description": poi.description,
    }
    # the gait from the parameter set's own, never from a neighbour another basin of this worker found first: a
    # seed 3e-12 different changes the integrator's step sequence and so verdicts at the edge (one payload gave
    # 3236 and 4972 evaluations so); every basin's result depends on its payload only
    try:
        state, support = P.gait_state(target, start=base, cache=GaitCache())
    except P.POIError as exc:
        return {**head, "outcome": "no_gait", "error": str(exc), "wall_s": time.perf_counter() - wall0}
    try:
        cycle = P.cycle_at_poi(target, poi, state, support, sample_dt=limits.sample_dt)
    except P.POIError as exc:
        return {**head, "outcome": "no_section", "error": str(exc), "wall_s": time.perf_counter() - wall0}
    oracle = P.SectionOracle(cycle, limits)
    time_left = float(payload["wall_time_limit"]) - (time.perf_counter() - wall0)
    stable: Callable[[np.ndarray], bool] = oracle
    if journal is not None:
        stable = JournaledOracle(oracle, journal, payload)
    try:
        edge = find_edge(stable, oracle.centre, edge_settings(payload, max(1.0, time_left)))
    finally:
        if isinstance(stable, JournaledOracle):
            stable.close()
    return {
        **head,
        "outcome": "ok" if edge.closed else "edge_open",
        **edge.to_dict(),
        "edge_points": len(edge.edge),
        "area": edge.area() if edge.closed else math.nan,
        "area_half_pi": edge.area(0.5 * math.pi) if edge.closed else math.nan,
        "cut_area_bound": edge.cut_area_bound(),
        "band_area_bound": edge.band_area_bound(),
        "outcomes": dict(oracle.outcomes),
        "cycle": {"step_period": cycle.step_period, "drift": cycle.drift},
        "contraction": cycle.contraction.to_dict() if cycle.contraction is not None else None,
        "saddle": cycle.saddle.to_dict() if cycle.saddle is not None else None,
        "wall_s": time.perf_counter() - wall0,
    }


def run_grid(
    payload: Mapping[str, Any], edge: np.ndarray, n: int, progress: Callable[[int, int], None] | None = None
) -> dict[str, Any]:
    """An n x n grid search over the edge's bounding box (+10 %), compared with the edge (figure 5.8)."""
    base = params_of(payload)
    target = base.replace(com_distance=float(payload["com_distance"]))
    poi = P.point_of_interest(int(payload["poi"]))
    limits = limits_of(payload)
    state, support = P.gait_state(target, start=base)
    oracle = P.SectionOracle(P.cycle_at_poi(target, poi, state, support, sample_dt=limits.sample_dt), limits)
    lo, hi = edge.min(axis=0), edge.max(axis=0)
    pad = 0.1 * (hi - lo)
    t0 = time.perf_counter()
    grid = grid_search(
        oracle,
        np.linspace(lo[0] - pad[0], hi[0] + pad[0], n),
        np.linspace(lo[1] - pad[1], hi[1] + pad[1], n),
        progress=progress,
    )
    wall = time.perf_counter() - t0
    edge_result = EdgeResult(oracle.centre, edge, np.ones(2), 0, True)
    return {
        **grid.to_dict(),
        "wall_s": wall,
        "agreement": grid_agreement(edge_result, grid),
        "area_cells": float(grid.stable.mean() * (hi - lo + 2 * pad).prod()),
    }
