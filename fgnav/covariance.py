"""Full GNSS covariances from the fix columns (RTKLIB's convention, which the readers keep): the sigmas and the
signed square roots of the off-diagonal covariances (``c = s·|s|``).

A neutral module below both the readers (:mod:`fgnav.io.rtklib` delivers the columns) and the measurement models
(:mod:`fgnav.models.stream` builds the measurement covariances from them).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import schema as S


def covariance_neu(df: pd.DataFrame, velocity: bool = False) -> np.ndarray:
    """Full (n, 3, 3) north-east-up covariance [m², or (m/s)² with ``velocity``] rebuilt from the RTKLIB sigmas
    and the signed square roots of the covariances (``c = s·|s|``)."""
    if velocity:
        sd = df[S.VEL_SIGMA].to_numpy()
        ne, eu, un = (df[c].to_numpy() for c in ("sdvne_mps", "sdveu_mps", "sdvun_mps"))
    else:
        sd = df[S.POS_SIGMA].to_numpy()
        ne, eu, un = (df[c].to_numpy() for c in ("sdne_m", "sdeu_m", "sdun_m"))
    P = np.zeros((len(df), 3, 3))
    P[:, 0, 0], P[:, 1, 1], P[:, 2, 2] = sd[:, 0] ** 2, sd[:, 1] ** 2, sd[:, 2] ** 2
    P[:, 0, 1] = P[:, 1, 0] = ne * np.abs(ne)
    P[:, 1, 2] = P[:, 2, 1] = eu * np.abs(eu)
    P[:, 2, 0] = P[:, 0, 2] = un * np.abs(un)
    return P


__all__ = ["covariance_neu"]
