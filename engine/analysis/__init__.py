"""Session analysis: push-by-push metrics, route segments and session figures computed
from recorded telemetry arrays. Pure numpy/scipy: no database, no web, no I/O."""

from engine.analysis.pushes import Push, PushParams, find_pushes, rim_power
from engine.analysis.segments import (
    RouteSegment,
    SegmentClass,
    SegmentParams,
    route_segments,
    segment_classes,
)
from engine.analysis.session import (
    ANALYSIS_VERSION,
    SessionMetrics,
    SessionSignals,
    SideSummary,
    Symmetry,
    analyse_session,
)

__all__ = [
    "ANALYSIS_VERSION",
    "Push",
    "PushParams",
    "RouteSegment",
    "SegmentClass",
    "SegmentParams",
    "SessionMetrics",
    "SessionSignals",
    "SideSummary",
    "Symmetry",
    "analyse_session",
    "find_pushes",
    "rim_power",
    "route_segments",
    "segment_classes",
]
