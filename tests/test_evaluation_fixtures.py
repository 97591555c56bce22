"""Synthetic trajectories for the evaluation tests (built by hand from closed-form motion, no backend involved)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from fgnav import schema as S
from fgnav.frames import R_ecef_ned, ecef_to_lla, lla_to_ecef, ned_to_ecef
from fgnav.types import Dataset, Solution

DEG = np.pi / 180.0
T0_S = 1.3e9  # a GPS time in 2021
ANCHOR = (35.0 * DEG, 137.0 * DEG, 50.0)


def circle_truth(rate_hz: float = 10.0, duration_s: float = 300.0, radius_m: float = 200.0, speed_mps: float = 10.0,
                 roll_deg: float = 2.0, pitch_deg: float = 1.0) -> pd.DataFrame:
    """A car driving clockwise circles (heading through 0/360 every lap) at constant speed, truth schema."""
    t = T0_S + np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    psi = speed_mps / radius_m * (t - T0_S)
    ned = np.stack([radius_m * np.sin(psi), radius_m * (1.0 - np.cos(psi)), np.zeros_like(psi)], axis=1)
    lat, lon, h = ecef_to_lla(ned_to_ecef(ned, ANCHOR))
    return pd.DataFrame({
        S.T: t, S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h,
        "vel_north_mps": speed_mps * np.cos(psi), "vel_east_mps": speed_mps * np.sin(psi),
        "vel_up_mps": np.zeros_like(t),
        "roll_deg": np.full_like(t, roll_deg), "pitch_deg": np.full_like(t, pitch_deg),
        "heading_deg": np.mod(psi / DEG, 360.0),
    })


def offset_positions(df: pd.DataFrame, offset_ned_m) -> pd.DataFrame:
    """Copy of ``df`` with every position moved by ``offset_ned_m`` ((3,) or (n, 3) NED [m], local frame)."""
    out = df.copy()
    lat, lon = df[S.LAT].to_numpy() * DEG, df[S.LON].to_numpy() * DEG
    pos = lla_to_ecef(lat, lon, df[S.H].to_numpy())
    off = np.broadcast_to(np.asarray(offset_ned_m, float), pos.shape)
    pos = pos + np.einsum("nij,nj->ni", R_ecef_ned(lat, lon), off)
    la, lo, h = ecef_to_lla(pos)
    out[S.LAT], out[S.LON], out[S.H] = la / DEG, lo / DEG, h
    return out


def make_dataset(truth: pd.DataFrame, gnss_every: int = 10, **kw) -> Dataset:
    """A Dataset around ``truth``: a zero IMU at the truth epochs and GNSS fixes at every ``gnss_every``-th one."""
    imu = pd.DataFrame({S.T: truth[S.T].to_numpy(), **{c: 0.0 for c in S.GYRO + S.ACC}})
    g = truth.iloc[::gnss_every][[S.T, S.LAT, S.LON, S.H]].reset_index(drop=True)
    g["sigma_north_m"], g["sigma_east_m"], g["sigma_up_m"] = 1.0, 1.0, 2.0
    kw.setdefault("t_display0_s", T0_S)
    return Dataset("synthetic", imu, g, truth, **kw)


def make_solution(traj: pd.DataFrame, backend: str = "ekf", **kw) -> Solution:
    cols = [c for c in traj.columns if c in S.SOLUTION_COLUMNS]
    return Solution(backend, traj[cols].copy(), **kw)


# --- the fixtures themselves must be right, or every test built on them is meaningless -----------------------

ATOL_VEL_FD_MPS = 1e-3  # 1 mm/s: central difference of 10 Hz circle positions


def test_circle_truth_velocity_is_the_derivative_of_its_positions():
    truth = circle_truth(rate_hz=10.0, duration_s=60.0)
    lat, lon = truth[S.LAT].to_numpy() * DEG, truth[S.LON].to_numpy() * DEG
    pos = lla_to_ecef(lat, lon, truth[S.H].to_numpy())
    t = truth[S.T].to_numpy()
    v_ecef = (pos[2:] - pos[:-2]) / (t[2:] - t[:-2])[:, None]
    v_ned = np.einsum("nji,nj->ni", R_ecef_ned(lat[1:-1], lon[1:-1]), v_ecef)
    want = truth[["vel_north_mps", "vel_east_mps"]].to_numpy()[1:-1]
    np.testing.assert_allclose(v_ned[:, :2], want, atol=ATOL_VEL_FD_MPS)


def test_offset_positions_moves_by_the_requested_ned_vector():
    truth = circle_truth(duration_s=5.0)
    moved = offset_positions(truth, [3.0, -4.0, 1.0])
    a = lla_to_ecef(truth[S.LAT].to_numpy() * DEG, truth[S.LON].to_numpy() * DEG, truth[S.H].to_numpy())
    b = lla_to_ecef(moved[S.LAT].to_numpy() * DEG, moved[S.LON].to_numpy() * DEG, moved[S.H].to_numpy())
    np.testing.assert_allclose(np.linalg.norm(b - a, axis=1), np.sqrt(26.0), atol=1e-6)
