"""The ``gnss`` baseline: the GNSS fixes themselves as a solution, so every table has a raw-GNSS row.

Positions are the antenna's; when the dataset knows the lever arm and the truth carries attitude, evaluation
moves the reference to the antenna instead (see :func:`fgnav.evaluation.errors`), so the row is honest
about what the receiver reported. Velocity is the receiver's where present; attitude is NaN.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import Config
from ..types import Dataset, Solution


def run(data: Dataset, cfg: Config, progress: bool = True) -> Solution:
    """Return the GNSS fixes used by the other backends (outages removed) as a :class:`Solution`."""
    t0 = time.perf_counter()
    g = data.gnss_available()
    traj = pd.DataFrame({S.T: g[S.T].to_numpy(float), S.LAT: g[S.LAT], S.LON: g[S.LON], S.H: g[S.H]})
    for c in S.POS_SIGMA:
        traj[c] = g[c].to_numpy(float)
    for c, sc in zip(S.VEL, S.VEL_SIGMA):
        traj[c] = g[c].to_numpy(float) if c in g else np.nan
        traj[sc] = g[sc].to_numpy(float) if sc in g else np.nan
    t_align = float(traj[S.T].iloc[0]) if len(traj) else float("nan")
    return Solution("gnss", traj, alignment_time_s=t_align, wall_time_s=time.perf_counter() - t0,
                    info={"point": "antenna", "n_fixes": int(len(traj))})
