"""Section ``[evaluation]``: sections of the drive to report, and figure options."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from .base import check


@dataclass(frozen=True)
class SectionConfig:
    """A named time range on the display clock (seconds from the dataset's display zero)."""

    name: str
    t_start_s: float
    t_end_s: float

    def __post_init__(self):
        check(self.t_end_s > self.t_start_s, f"evaluation.sections[{self.name}].t_end_s", "must be > t_start_s")
        check(self.name not in ("all", "converged"), f"evaluation.sections[{self.name}].name",
              "'all' and 'converged' are reserved")


@dataclass(frozen=True)
class EvaluationConfig:
    sections: list[SectionConfig] = field(default_factory=list)
    #: the `converged` section starts this long after the backend's alignment time [s]
    converged_after_alignment_s: float = 60.0
    #: evaluate at this rate [Hz] (solution epochs nearest to a regular grid); 0 = at every solution epoch
    rate_hz: float = 1.0
    figures: bool = True
    #: file of the run's solution: `csv` (solution.csv) or `parquet` (solution.parquet: columnar, binary, about a
    #: tenth of the CSV's size and writing time for full-rate output; read with pandas / pyarrow / polars)
    solution_format: Literal["csv", "parquet"] = "csv"

    def __post_init__(self):
        check(self.converged_after_alignment_s >= 0, "evaluation.converged_after_alignment_s", "must be >= 0")
        check(self.rate_hz >= 0, "evaluation.rate_hz", "must be >= 0")
