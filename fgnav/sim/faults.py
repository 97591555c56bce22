"""Fault injectors for the fault-injection matrix (issue 8, "Faults while running").

Every injector takes a :class:`fgnav.types.Dataset`, leaves it unchanged and returns ``(faulty_dataset, Fault)``:
a shallow copy whose IMU or GNSS frame is a new DataFrame, and a :class:`Fault` record of what was injected
(window, rows of the ORIGINAL stream, magnitudes), so a test can state its expected outcome from the record.

GNSS
    :func:`gnss_outage`       fixes removed over [t_start, t_end) (``duration_s=None``: GNSS never returns);
                              the window is also appended to ``Dataset.outages`` so evaluation sees it.
    :func:`gnss_outliers`     a stated fraction of the fixes displaced by 10-200 m (uniform magnitude, direction
                              uniform on the sphere: random sign in every axis); sigmas and velocities unchanged
                              (a multipath/NLOS position jump the receiver does not know about).
    :func:`gnss_time_offset`  every fix stamped ``offset_s`` late (t_stamp = t_true + offset): the receiver's
                              clock mapping is off; a moving antenna then appears ``speed × offset`` behind.
    :func:`gnss_zero_intervals` extra copies of fixes ``spacing_s`` (1 µs … 1 ns) after the original: epochs of
                              (almost) zero length, which the schema's duplicate check does not catch.
IMU
    :func:`imu_dropout`       rows lost over a window; the first row after the gap keeps its own mean rate, which
                              by the fgnav convention (a row holds the mean over (t[k-1], t[k]]) is then held
                              over the whole gap (the bridge). A few samples: negligible; seconds: a real error.
    :func:`imu_spike_burst`   samples replaced by rail-to-rail values (± full scale, random sign per axis):
                              an electrical fault. Rotates the attitude by a random walk of about
                              ``full_scale × dt × √n`` rad per axis: a naive filter diverges.
    :func:`imu_saturation`    every channel stuck at + full scale over the window (a latched register).
    :func:`imu_corrupt_segment` samples replaced by a value (NaN, inf, 1e9 ...): a corrupted file segment.
    :func:`imu_zero_intervals` extra rows stamped ``spacing_s`` after existing ones (zero-length intervals).
Both
    :func:`information_void`  no IMU and no GNSS over a window (a logger that stopped): the one IMU row after the
                              void is the only information about it.

Full-scale defaults are those of a typical MEMS/industrial IMU: ±450 deg/s (7.85 rad/s) and ±16 g.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import STANDARD_GRAVITY_MPS2
from ..frames import R_ecef_ned, ecef_to_lla, lla_to_ecef
from ..types import Dataset

#: default gyro full scale: ±450 deg/s [rad/s]
GYRO_FULL_SCALE_RADPS = np.deg2rad(450.0)
#: default accelerometer full scale: ±16 g [m/s²]
ACC_FULL_SCALE_MPS2 = 16.0 * STANDARD_GRAVITY_MPS2


@dataclass(frozen=True)
class Fault:
    """What an injector did.

    kind : injector name (``gnss_outage``, ``imu_dropout`` ...)
    stream : ``gnss``, ``imu`` or ``both``
    t_start_s, t_end_s : affected time window on the data clock (whole record for a time offset)
    rows : rows of the ORIGINAL stream that were removed, displaced or replaced
    params : the injector's parameters and drawn values (e.g. ``offsets_ned_m`` (n, 3) of outliers)
    """

    kind: str
    stream: str
    t_start_s: float
    t_end_s: float
    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    params: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return self.t_end_s - self.t_start_s

    @property
    def n(self) -> int:
        return int(np.asarray(self.rows).size)


def _copy(ds: Dataset, imu: pd.DataFrame | None = None, gnss: pd.DataFrame | None = None) -> Dataset:
    out = copy.copy(ds)
    out.imu = ds.imu if imu is None else imu.reset_index(drop=True)
    out.gnss = ds.gnss if gnss is None else gnss.reset_index(drop=True)
    out.outages = list(ds.outages)
    out.sections = dict(ds.sections)
    out.meta = {**ds.meta, "faults": list(ds.meta.get("faults", []))}
    return out


def _record(ds: Dataset, fault: Fault) -> None:
    ds.meta["faults"].append({"kind": fault.kind, "t_start_s": fault.t_start_s, "t_end_s": fault.t_end_s,
                              "n": fault.n})


def _window_rows(t: np.ndarray, t_start_s: float, t_end_s: float) -> np.ndarray:
    return np.flatnonzero((t >= t_start_s) & (t < t_end_s))


# --- GNSS ----------------------------------------------------------------------------------------------------

def gnss_outage(ds: Dataset, t_start_s: float, duration_s: float | None) -> tuple[Dataset, Fault]:
    """Remove the fixes in [t_start_s, t_start_s + duration_s); ``duration_s=None``: to the end (never returns)."""
    t = ds.gnss[S.T].to_numpy(float)
    t_end = float(max(t[-1], ds.imu[S.T].iloc[-1])) + 1.0 if duration_s is None else t_start_s + float(duration_s)
    rows = _window_rows(t, t_start_s, t_end)
    out = _copy(ds, gnss=ds.gnss.drop(index=ds.gnss.index[rows]))
    out.outages.append((float(t_start_s), float(t_end)))
    f = Fault("gnss_outage", "gnss", float(t_start_s), float(t_end), rows,
              {"duration_s": duration_s, "never_returns": duration_s is None})
    _record(out, f)
    return out, f


def displace_fixes(gnss: pd.DataFrame, rows: np.ndarray, offsets_ned_m: np.ndarray) -> pd.DataFrame:
    """Copy of ``gnss`` with the positions of ``rows`` moved by ``offsets_ned_m`` (n, 3), NED at each fix [m]
    (exact: p_ecef' = p_ecef + R_ecef_ned d, converted back to latitude, longitude, height)."""
    g = gnss.copy()
    lat = np.deg2rad(g[S.LAT].to_numpy(float)[rows])
    lon = np.deg2rad(g[S.LON].to_numpy(float)[rows])
    p = lla_to_ecef(lat, lon, g[S.H].to_numpy(float)[rows])
    d = np.asarray(offsets_ned_m, float).reshape(-1, 3)
    lat2, lon2, h2 = ecef_to_lla(p + np.einsum("nij,nj->ni", R_ecef_ned(lat, lon), d))
    cols = [g.columns.get_loc(c) for c in (S.LAT, S.LON, S.H)]
    g.iloc[rows, cols[0]] = np.rad2deg(lat2)
    g.iloc[rows, cols[1]] = np.rad2deg(lon2)
    g.iloc[rows, cols[2]] = h2
    return g


def gnss_outliers(ds: Dataset, fraction: float, seed: int, min_m: float = 10.0, max_m: float = 200.0,
                  t_from_s: float | None = None, t_to_s: float | None = None,
                  min_separation: int = 2) -> tuple[Dataset, Fault]:
    """Displace ``round(fraction × n_eligible)`` fixes by a magnitude uniform in [min_m, max_m] [m] along a
    direction uniform on the sphere.

    Eligible fixes lie in [t_from_s, t_to_s]; chosen fixes are at least ``min_separation`` rows apart (isolated
    outliers, so a gate that resets after a run of rejections is not triggered by the injection itself).
    ``params["offsets_ned_m"]`` (n, 3) and ``params["magnitude_m"]`` (n,) hold the drawn offsets.
    """
    if not 0.0 < fraction <= 1.0 / max(min_separation, 1):
        raise ValueError(f"fraction must be in (0, 1/min_separation], got {fraction!r}")
    rng = np.random.default_rng(seed)
    t = ds.gnss[S.T].to_numpy(float)
    lo = -np.inf if t_from_s is None else t_from_s
    hi = np.inf if t_to_s is None else t_to_s
    elig = np.flatnonzero((t >= lo) & (t <= hi))
    n = int(round(fraction * elig.size))
    # draw on a grid of spacing min_separation so the chosen rows never touch
    slots = elig[::max(min_separation, 1)]
    rows = np.sort(rng.choice(slots, size=min(n, slots.size), replace=False))
    mag = rng.uniform(min_m, max_m, rows.size)
    u = rng.standard_normal((rows.size, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    off = u * mag[:, None]
    out = _copy(ds, gnss=displace_fixes(ds.gnss, rows, off))
    f = Fault("gnss_outliers", "gnss", float(t[rows].min()) if rows.size else lo,
              float(t[rows].max()) if rows.size else hi, rows,
              {"fraction": fraction, "min_m": min_m, "max_m": max_m, "offsets_ned_m": off, "magnitude_m": mag,
               "t_s": t[rows], "seed": seed})
    _record(out, f)
    return out, f


def gnss_time_offset(ds: Dataset, offset_s: float) -> tuple[Dataset, Fault]:
    """Stamp every fix ``offset_s`` late: t_stamp = t_true + offset_s (fixes beyond the IMU record dropped)."""
    g = ds.gnss.copy()
    g[S.T] = g[S.T].to_numpy(float) + float(offset_s)
    t_imu_end = float(ds.imu[S.T].iloc[-1])
    keep = g[S.T].to_numpy() <= t_imu_end
    out = _copy(ds, gnss=g.loc[keep])
    t = out.gnss[S.T].to_numpy(float)
    f = Fault("gnss_time_offset", "gnss", float(t[0]), float(t[-1]), np.arange(int(keep.sum())),
              {"offset_s": float(offset_s)})
    _record(out, f)
    return out, f


def gnss_zero_intervals(ds: Dataset, t_s: list[float], copies: int = 2, spacing_s: float = 1e-9
                        ) -> tuple[Dataset, Fault]:
    """After the fix nearest each time in ``t_s``, insert ``copies`` copies stamped ``spacing_s`` apart."""
    g = ds.gnss
    t = g[S.T].to_numpy(float)
    rows = np.unique([int(np.argmin(np.abs(t - x))) for x in t_s])
    extra = []
    for r in rows:
        for i in range(1, copies + 1):
            row = g.iloc[[r]].copy()
            row[S.T] = t[r] + i * spacing_s
            extra.append(row)
    out_g = pd.concat([g, *extra]).sort_values(S.T, kind="stable")
    out = _copy(ds, gnss=out_g)
    f = Fault("gnss_zero_intervals", "gnss", float(t[rows].min()), float(t[rows].max() + copies * spacing_s), rows,
              {"copies": copies, "spacing_s": spacing_s})
    _record(out, f)
    return out, f


# --- IMU -----------------------------------------------------------------------------------------------------

def _imu_rows(ds: Dataset, t_start_s: float, duration_s: float | None, n_samples: int | None) -> np.ndarray:
    t = ds.imu[S.T].to_numpy(float)
    k0 = int(np.searchsorted(t, t_start_s, side="left"))
    if n_samples is not None:
        return np.arange(k0, min(k0 + int(n_samples), t.size - 1))
    return _window_rows(t, t_start_s, t_start_s + float(duration_s))


def imu_dropout(ds: Dataset, t_start_s: float, duration_s: float | None = None, n_samples: int | None = None
                ) -> tuple[Dataset, Fault]:
    """Lose the IMU rows from ``t_start_s`` on: ``n_samples`` rows, or all rows in [t_start_s, +duration_s).

    ``params["gap_s"]`` is the resulting interval between the rows around the gap.
    """
    if (duration_s is None) == (n_samples is None):
        raise ValueError("give exactly one of duration_s and n_samples")
    rows = _imu_rows(ds, t_start_s, duration_s, n_samples)
    t = ds.imu[S.T].to_numpy(float)
    gap = float(t[rows[-1] + 1] - t[rows[0] - 1])
    out = _copy(ds, imu=ds.imu.drop(index=ds.imu.index[rows]))
    f = Fault("imu_dropout", "imu", float(t[rows[0] - 1]), float(t[rows[-1] + 1]), rows,
              {"n_samples": int(rows.size), "gap_s": gap})
    _record(out, f)
    return out, f


def _replace_imu(ds: Dataset, rows: np.ndarray, gyro: np.ndarray, acc: np.ndarray, kind: str, params: dict
                 ) -> tuple[Dataset, Fault]:
    imu = ds.imu.copy()
    imu.iloc[rows, [imu.columns.get_loc(c) for c in S.GYRO]] = gyro
    imu.iloc[rows, [imu.columns.get_loc(c) for c in S.ACC]] = acc
    t = ds.imu[S.T].to_numpy(float)
    out = _copy(ds, imu=imu)
    f = Fault(kind, "imu", float(t[rows[0] - 1]), float(t[rows[-1]]), rows, params)
    _record(out, f)
    return out, f


def imu_interpolated(ds: Dataset, t_start_s: float, duration_s: float) -> tuple[Dataset, Fault]:
    """A dropout filled by linear interpolation: the rows in [t_start_s, +duration_s) replaced by the straight line
    between the rows around them (what a logger or a resampling converter writes for missing samples).
    ``params["stretch_s"]`` is the interval between those two rows."""
    rows = _imu_rows(ds, t_start_s, duration_s, None)
    t = ds.imu[S.T].to_numpy(float)
    a, b = rows[0] - 1, rows[-1] + 1
    w = ((t[rows] - t[a]) / (t[b] - t[a]))[:, None]
    g = ds.imu[S.GYRO].to_numpy(float)
    f = ds.imu[S.ACC].to_numpy(float)
    return _replace_imu(ds, rows, g[a] + w * (g[b] - g[a]), f[a] + w * (f[b] - f[a]), "imu_interpolated",
                        {"n_samples": int(rows.size), "stretch_s": float(t[b] - t[a])})


def imu_spike_burst(ds: Dataset, t_start_s: float, duration_s: float, seed: int,
                    gyro_full_scale_radps: float = GYRO_FULL_SCALE_RADPS,
                    acc_full_scale_mps2: float = ACC_FULL_SCALE_MPS2) -> tuple[Dataset, Fault]:
    """Replace the samples in [t_start_s, +duration_s) by ± full scale with a random sign per sample and axis."""
    rows = _imu_rows(ds, t_start_s, duration_s, None)
    rng = np.random.default_rng(seed)
    sg = rng.choice([-1.0, 1.0], size=(rows.size, 3))
    sa = rng.choice([-1.0, 1.0], size=(rows.size, 3))
    return _replace_imu(ds, rows, sg * gyro_full_scale_radps, sa * acc_full_scale_mps2, "imu_spike_burst",
                        {"seed": seed, "gyro_full_scale_radps": gyro_full_scale_radps,
                         "acc_full_scale_mps2": acc_full_scale_mps2, "n_samples": int(rows.size)})


def imu_saturation(ds: Dataset, t_start_s: float, duration_s: float,
                   gyro_full_scale_radps: float = GYRO_FULL_SCALE_RADPS,
                   acc_full_scale_mps2: float = ACC_FULL_SCALE_MPS2) -> tuple[Dataset, Fault]:
    """Every channel latched at + full scale over [t_start_s, +duration_s)."""
    rows = _imu_rows(ds, t_start_s, duration_s, None)
    g = np.full((rows.size, 3), gyro_full_scale_radps)
    a = np.full((rows.size, 3), acc_full_scale_mps2)
    return _replace_imu(ds, rows, g, a, "imu_saturation",
                        {"gyro_full_scale_radps": gyro_full_scale_radps, "acc_full_scale_mps2": acc_full_scale_mps2,
                         "n_samples": int(rows.size)})


def imu_corrupt_segment(ds: Dataset, t_start_s: float, duration_s: float, value: float = np.nan
                        ) -> tuple[Dataset, Fault]:
    """Every IMU channel over [t_start_s, +duration_s) replaced by ``value`` (NaN, inf, 1e9 ...)."""
    rows = _imu_rows(ds, t_start_s, duration_s, None)
    v = np.full((rows.size, 3), float(value))
    return _replace_imu(ds, rows, v, v, "imu_corrupt_segment", {"value": float(value), "n_samples": int(rows.size)})


def imu_zero_intervals(ds: Dataset, t_s: list[float], spacing_s: float = 1e-9) -> tuple[Dataset, Fault]:
    """After the IMU row nearest each time in ``t_s``, insert a copy stamped ``spacing_s`` later."""
    imu = ds.imu
    t = imu[S.T].to_numpy(float)
    rows = np.unique([int(np.argmin(np.abs(t - x))) for x in t_s])
    extra = imu.iloc[rows].copy()
    extra[S.T] = t[rows] + spacing_s
    out = _copy(ds, imu=pd.concat([imu, extra]).sort_values(S.T, kind="stable"))
    f = Fault("imu_zero_intervals", "imu", float(t[rows].min()), float(t[rows].max() + spacing_s), rows,
              {"spacing_s": spacing_s})
    _record(out, f)
    return out, f


# --- both ----------------------------------------------------------------------------------------------------

def information_void(ds: Dataset, t_start_s: float, duration_s: float) -> tuple[Dataset, Fault]:
    """No IMU rows and no GNSS fixes in [t_start_s, +duration_s) (the logger stopped)."""
    d1, f_g = gnss_outage(ds, t_start_s, duration_s)
    d2, f_i = imu_dropout(d1, t_start_s, duration_s=duration_s)
    d2.meta["faults"] = d2.meta["faults"][:-2]
    f = Fault("information_void", "both", float(t_start_s), float(t_start_s + duration_s), f_i.rows,
              {"gnss_rows": f_g.rows, "gap_s": f_i.params["gap_s"]})
    _record(d2, f)
    return d2, f


__all__ = ["Fault", "GYRO_FULL_SCALE_RADPS", "ACC_FULL_SCALE_MPS2", "gnss_outage", "gnss_outliers", "displace_fixes",
           "gnss_time_offset", "gnss_zero_intervals", "imu_dropout", "imu_spike_burst", "imu_saturation",
           "imu_corrupt_segment", "imu_zero_intervals", "information_void"]
