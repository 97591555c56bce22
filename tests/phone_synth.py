"""Synthetic phone data for the pre-processing tests: a Moto-X-grade sim drive and a synthesized magnetometer.

Not a test module (no ``test_`` prefix): helpers imported by ``test_preprocess_apply.py`` and
``test_phone_pipeline.py``.
"""

from __future__ import annotations

import numpy as np

from fgnav import schema as S
from fgnav.config import DatasetConfig
from fgnav.constants import DEG
from fgnav.datasets import load_dataset
from fgnav.rotations import euler_to_R

#: the sim drive: 120 s standstill, a figure-8 at 5 m/s, then one city block (turns, hills, stops)
SIM_DURATION_S = 560.0
#: synthetic Earth field (Calgary-like): magnitude, inclination (down positive), declination (east positive)
FIELD_UT, INCLINATION_DEG, DECLINATION_DEG = 55.0, 73.0, 14.0
#: hard iron [µT] and soft iron (symmetric, a few per cent) of the synthetic phone
HARD_IRON_UT = np.array([22.0, -14.0, 35.0])
SOFT_IRON = np.array([[1.03, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])
MAG_NOISE_UT = 0.4


def phone_sim(seed: int = 3, duration_s: float = SIM_DURATION_S):
    """Moto-X-grade IMU and phone fixes (accuracy, speed, course; no velocity) on the sim car drive."""
    return load_dataset(DatasetConfig(name="phone-sim", kind="sim",
                                      options={"imu_grade": "motox", "gnss_model": "phone", "seed": seed,
                                               "duration_s": duration_s}))


def field_ned_ut() -> np.ndarray:
    """Earth field in NED [µT] from the magnitude, inclination and declination above."""
    inc, dec = INCLINATION_DEG * DEG, DECLINATION_DEG * DEG
    return FIELD_UT * np.array([np.cos(inc) * np.cos(dec), np.cos(inc) * np.sin(dec), np.sin(inc)])


def truth_attitude_at(data, t_s) -> np.ndarray:
    """(n, 3) truth roll, pitch, heading [rad] interpolated at ``t_s`` (heading unwrapped before)."""
    tt = data.truth[S.T].to_numpy(float)
    out = []
    for col in S.ATT:
        a = data.truth[col].to_numpy(float) * DEG
        out.append(np.interp(t_s, tt, np.unwrap(a)))
    return np.column_stack(out)


def add_magnetometer(data, seed: int = 7, heading_gain: float = 1.0):
    """Add ``mag_*_ut`` columns: m_b = W R_b_n B_n + V + noise along the truth attitude (in place; returns data).

    ``heading_gain`` < 1 makes a magnetometer that follows the turns with only that fraction of their amplitude
    (the Moto-X failure): the field is rotated by the heading ``ψ0 + gain (ψ - ψ0)`` instead of ψ.
    """
    rng = np.random.default_rng(seed)
    t = data.imu[S.T].to_numpy(float)
    att = truth_attitude_at(data, t)
    psi = att[:, 0 + 2]
    psi = psi[0] + heading_gain * (psi - psi[0])
    R_n_b = euler_to_R(att[:, 0], att[:, 1], psi)  # (n, 3, 3)
    b_b = np.einsum("nji,j->ni", R_n_b, field_ned_ut())  # R_b_n B_n
    m = b_b @ SOFT_IRON.T + HARD_IRON_UT + rng.standard_normal(b_b.shape) * MAG_NOISE_UT
    for j, col in enumerate(S.MAG):
        data.imu[col] = m[:, j]
    return data
