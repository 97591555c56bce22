"""Section ``[graph]``: the GTSAM factor graph (isam2 and batch backends)."""

from __future__ import annotations

from dataclasses import dataclass

from .base import check


@dataclass(frozen=True)
class GraphConfig:
    #: keyframe rate where GNSS is missing [Hz]
    keyframe_rate_hz: float = 1.0
    #: fixed-lag window of the incremental smoother [s]
    lag_s: float = 10.0
    use_earth_rate: bool = True

    def __post_init__(self):
        check(self.keyframe_rate_hz > 0, "graph.keyframe_rate_hz", "must be > 0")
        check(self.lag_s > 0, "graph.lag_s", "must be > 0")
