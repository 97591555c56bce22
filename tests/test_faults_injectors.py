"""The fault injectors of :mod:`fgnav.sim.faults` themselves: what they change, what they leave alone."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.constants import DEG
from fgnav.frames import R_ned_ecef, lla_to_ecef
from fgnav.sim import faults as F
from fgnav.sim import gnss as simg
from fgnav.sim import imu as simi
from fgnav.sim import trajectory as simt
from fgnav.types import Dataset

ATOL_POS_M = 1e-4          # 0.1 mm: exact ECEF displacement
ATOL_T_S = 1e-9


@pytest.fixture(scope="module")
def ds() -> Dataset:
    segs = [simt.Stop(10.0), simt.Straight(10.0, 10.0), simt.Turn(90.0, 10.0), simt.Straight(30.0)]
    traj = simt.from_segments(segs, (48.0 * DEG, 11.0 * DEG, 500.0), t_start_s=2000.0)
    imu, _ = simi.simulate_imu(traj, simi.grade("hg4930"), 1)
    t_fix = np.arange(2001.0, traj.t_end_s - 0.5, 1.0)
    gnss = simg.simulate_fixes(traj, t_fix, simg.SPP, 2, lever_arm_b_m=np.zeros(3))
    return Dataset("inj", imu, gnss, None, lever_arm_b_m=np.zeros(3))


def _unchanged(ds, imu, gnss):
    assert ds.imu is imu and ds.gnss is gnss and ds.outages == [] and "faults" not in ds.meta


def test_outage_removes_the_window_and_records_it(ds):
    imu, gnss = ds.imu, ds.gnss
    out, f = F.gnss_outage(ds, 2010.0, 15.0)
    _unchanged(ds, imu, gnss)
    t = out.gnss[S.T].to_numpy()
    assert f.n == 15 and len(out.gnss) == len(gnss) - 15
    assert not np.any((t >= 2010.0) & (t < 2025.0))
    assert out.outages == [(2010.0, 2025.0)] and out.meta["faults"][0]["kind"] == "gnss_outage"
    never, g = F.gnss_outage(ds, 2030.0, None)
    assert g.params["never_returns"] and never.gnss[S.T].max() < 2030.0
    assert never.outages[0][1] > ds.imu[S.T].iloc[-1]


def test_outliers_fraction_magnitudes_directions_and_isolation(ds):
    out, f = F.gnss_outliers(ds, 0.2, seed=3, min_m=10.0, max_m=200.0, t_from_s=2005.0)
    n_elig = int(np.sum(ds.gnss[S.T].to_numpy() >= 2005.0))
    assert f.n == round(0.2 * n_elig)
    assert np.all(np.diff(f.rows) >= 2)
    mag = np.linalg.norm(f.params["offsets_ned_m"], axis=1)
    np.testing.assert_allclose(mag, f.params["magnitude_m"])
    assert mag.min() >= 10.0 and mag.max() <= 200.0
    a, b = out.gnss.iloc[f.rows], ds.gnss.iloc[f.rows]
    lat, lon = b[S.LAT].to_numpy() * DEG, b[S.LON].to_numpy() * DEG
    d = lla_to_ecef(a[S.LAT].to_numpy() * DEG, a[S.LON].to_numpy() * DEG, a[S.H].to_numpy()) - \
        lla_to_ecef(lat, lon, b[S.H].to_numpy())
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R_ned_ecef(lat, lon), d), f.params["offsets_ned_m"],
                               atol=ATOL_POS_M)
    others = np.setdiff1d(np.arange(len(ds.gnss)), f.rows)
    np.testing.assert_array_equal(out.gnss.iloc[others].to_numpy(), ds.gnss.iloc[others].to_numpy())
    with pytest.raises(ValueError, match="fraction"):
        F.gnss_outliers(ds, 0.7, seed=1)


def test_time_offset_shifts_every_stamp(ds):
    out, f = F.gnss_time_offset(ds, 0.2)
    n = len(out.gnss)
    np.testing.assert_allclose(out.gnss[S.T].to_numpy(), ds.gnss[S.T].to_numpy()[:n] + 0.2, atol=ATOL_T_S)
    np.testing.assert_array_equal(out.gnss[S.LAT].to_numpy(), ds.gnss[S.LAT].to_numpy()[:n])
    assert out.gnss[S.T].iloc[-1] <= ds.imu[S.T].iloc[-1] and f.params["offset_s"] == 0.2


def test_imu_dropout_samples_and_window(ds):
    t = ds.imu[S.T].to_numpy()
    dt = float(np.median(np.diff(t)))
    out, f = F.imu_dropout(ds, 2012.0, n_samples=3)
    assert f.n == 3 and len(out.imu) == len(ds.imu) - 3
    assert abs(f.params["gap_s"] - 4 * dt) < 1e-6
    assert S.imu_gaps(out.imu)[0].length_s == pytest.approx(4 * dt, abs=1e-6)
    out2, f2 = F.imu_dropout(ds, 2012.0, duration_s=2.0)
    assert abs(f2.params["gap_s"] - (2.0 + dt)) < 1.5 * dt
    with pytest.raises(ValueError, match="exactly one"):
        F.imu_dropout(ds, 2012.0)


def test_imu_replacements(ds):
    out, f = F.imu_spike_burst(ds, 2015.0, 0.5, seed=2)
    g = out.imu[S.GYRO].to_numpy()[f.rows]
    a = out.imu[S.ACC].to_numpy()[f.rows]
    np.testing.assert_allclose(np.abs(g), F.GYRO_FULL_SCALE_RADPS)
    np.testing.assert_allclose(np.abs(a), F.ACC_FULL_SCALE_MPS2)
    assert 0.3 < np.mean(g > 0) < 0.7                      # random signs
    others = np.setdiff1d(np.arange(len(ds.imu)), f.rows)
    np.testing.assert_array_equal(out.imu.iloc[others].to_numpy(), ds.imu.iloc[others].to_numpy())
    sat, fs = F.imu_saturation(ds, 2015.0, 1.0)
    np.testing.assert_allclose(sat.imu[S.GYRO].to_numpy()[fs.rows], F.GYRO_FULL_SCALE_RADPS)
    bad, fb = F.imu_corrupt_segment(ds, 2015.0, 0.2)
    assert np.isnan(bad.imu[S.GYRO + S.ACC].to_numpy()[fb.rows]).all() and fb.n == 20
    assert np.isfinite(ds.imu[S.GYRO + S.ACC].to_numpy()).all()


def test_zero_intervals_pass_schema_validation(ds):
    g, fg = F.gnss_zero_intervals(ds, [2010.0, 2020.0], copies=2, spacing_s=1e-9)
    assert len(g.gnss) == len(ds.gnss) + 4 and fg.n == 2
    S.validate_gnss(g.gnss.copy(), check_units=False)          # not exact duplicates: the schema accepts them
    i, fi = F.imu_zero_intervals(ds, [2010.0], spacing_s=1e-9)
    assert len(i.imu) == len(ds.imu) + 1
    S.validate_imu(i.imu.copy(), report_gaps=False)


def test_information_void_removes_both_streams(ds):
    out, f = F.information_void(ds, 2020.0, 10.0)
    ti, tg = out.imu[S.T].to_numpy(), out.gnss[S.T].to_numpy()
    assert not np.any((ti >= 2020.0) & (ti < 2030.0)) and not np.any((tg >= 2020.0) & (tg < 2030.0))
    assert f.params["gap_s"] > 10.0 and [x["kind"] for x in out.meta["faults"]] == ["information_void"]


def test_check_imu_for_run_names_the_bad_row_and_warns_only_for_long_gaps(ds):
    bad, f = F.imu_corrupt_segment(ds, 2015.0, 0.05)
    with pytest.raises(S.InputError, match=r"column 'gyro_x_radps', row \d+: NaN value") as e:
        S.check_imu_for_run(bad.imu, source="x")
    assert e.value.row == int(f.rows[0])
    short, _ = F.imu_dropout(ds, 2012.0, n_samples=3)            # 40 ms: bridged silently
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert S.check_imu_for_run(short.imu) == []
    long_, fl = F.imu_dropout(ds, 2012.0, duration_s=2.0)
    with pytest.warns(S.InputWarning, match=r"1 IMU gap\(s\) longer than 0.1 s, longest 2.0\d\d s"):
        gaps = S.check_imu_for_run(long_.imu)
    assert len(gaps) == 1 and gaps[0].length_s == pytest.approx(fl.params["gap_s"])
