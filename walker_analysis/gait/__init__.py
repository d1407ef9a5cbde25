"""Gait measurement from the sensors (thesis 3.4): heel-strike detection (:mod:`.heel_strike`), steps from
strikes and the inner-leg angle (:mod:`.gait_estimation`), and the pipeline the live node and the offline
tools share (:mod:`.pipeline`: validation, chain-break rules, :func:`~.pipeline.analyze_arrays`)."""

from .gait_estimation import StepBounds, StepEstimator, WalkerGeometry, acceleration_magnitude, inner_leg_angle
from .heel_strike import EV_LEVEL, EV_PEAK, EV_PEAK_TIME, EV_SAMPLE, EV_TIME, DetectorConfig, HeelStrikeDetector
from .pipeline import GaitPipeline, GaitStats, OfflineAnalysis, PipelineConfig, SampleValidator, analyze_arrays

__all__ = [
    "StepBounds",
    "StepEstimator",
    "WalkerGeometry",
    "acceleration_magnitude",
    "inner_leg_angle",
    "EV_LEVEL",
    "EV_PEAK",
    "EV_PEAK_TIME",
    "EV_SAMPLE",
    "EV_TIME",
    "DetectorConfig",
    "HeelStrikeDetector",
    "GaitPipeline",
    "GaitStats",
    "OfflineAnalysis",
    "PipelineConfig",
    "SampleValidator",
    "analyze_arrays",
]
