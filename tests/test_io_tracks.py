"""The KF-GINS ``.nav`` and TUM files a run writes beside ``solution.csv``, and ``.nav`` truths for evaluation
(with and without attitude / velocity)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.io import kfgins, tracks
from fgnav.io.solution import read_reference_file
from fgnav.rotations import quat_to_R

#: metres per degree of latitude, near enough for a 100 m check [m/deg]
M_PER_DEG_LAT = 111_000.0


def _traj(n=50):
    t = 1.4e9 + np.arange(n) * 0.5
    return pd.DataFrame({S.T: t, S.LAT: 40.0 + 1e-5 * np.arange(n), S.LON: -105.0 + 0.0 * t, S.H: 1600.0 + 0 * t,
                         "vel_north_mps": 2.2 + 0 * t, "vel_east_mps": 0 * t, "vel_up_mps": 0 * t,
                         "roll_deg": 0 * t, "pitch_deg": 0 * t, "heading_deg": 90.0 + 0 * t})


def test_tum_positions_are_local_enu_and_the_quaternion_body_flu(tmp_path):
    p = tracks.write_tum(_traj(), tmp_path / "s.tum")
    x = np.loadtxt(p)
    assert x.shape == (50, 8)
    # northwards by 1e-5 deg per row: ENU y grows by ~1.11 m per row, x and z stay ~0
    np.testing.assert_allclose(x[:, 2], M_PER_DEG_LAT * 1e-5 * np.arange(50), rtol=0.01)
    np.testing.assert_allclose(x[:, [1, 3]], 0.0, atol=1e-3)
    # heading 90 deg (facing east): the body x (forward) axis is ENU +x, body z (up) is ENU +z
    R_enu_flu = quat_to_R(np.r_[x[0, 7], x[0, 4:7]])
    np.testing.assert_allclose(R_enu_flu[:, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R_enu_flu[:, 2], [0, 0, 1], atol=1e-12)


def test_nav_round_trip_and_no_file_without_attitude(tmp_path):
    traj = _traj()
    back = kfgins.read_kfgins_nav(tracks.write_nav(traj, tmp_path / "s.nav"))
    np.testing.assert_allclose(back[S.T], traj[S.T], atol=1e-6)
    np.testing.assert_allclose(back[S.ATT + S.VEL].to_numpy(), traj[S.ATT + S.VEL].to_numpy(), atol=1e-9)
    no_att = traj.assign(roll_deg=np.nan)
    assert tracks.write_tracks(no_att, tmp_path / "none") == []


@pytest.mark.parametrize("ncols", [11, 8, 5])
def test_reference_nav_with_or_without_attitude_and_velocity(tmp_path, ncols):
    p = tracks.write_nav(_traj(), tmp_path / "full.nav")
    cut = tmp_path / f"ref{ncols}.nav"
    np.savetxt(cut, np.loadtxt(p)[:, :ncols], fmt="%.17g")
    ref = read_reference_file(cut)
    assert (S.ATT[0] in ref) == (ncols == 11)
    assert (S.VEL[0] in ref) == (ncols >= 8)
    np.testing.assert_allclose(ref[S.LAT], _traj()[S.LAT], atol=1e-12)


def test_reference_nav_with_a_wrong_width_names_the_file(tmp_path):
    p = tmp_path / "bad.nav"
    p.write_text("2300 1000 40 -105 1600 1 2\n")
    with pytest.raises(S.InputError, match="bad.nav.*11 or 8 or 5 columns"):
        read_reference_file(p)


#: rows per chunk in the chunked-writing test: smaller than the track, not a divisor of its length
SMALL_TRACK_CHUNK = 7


@pytest.mark.parametrize("writer", ["write_tum", "write_nav"])
def test_tracks_written_in_chunks_are_the_same_bytes(tmp_path, monkeypatch, writer):
    """The track files are converted and written TRACK_CHUNK rows at a time: with tiny chunks, and rows without
    attitude in the middle and at the start (skipped), the file is byte for byte the one-chunk file."""
    traj = _traj(50)
    traj["heading_deg"] = np.linspace(0.0, 359.0, 50)
    traj["roll_deg"] = np.linspace(-3.0, 3.0, 50)
    traj.loc[[0, 20, 21, 33], "pitch_deg"] = np.nan
    one = getattr(tracks, writer)(traj, tmp_path / "one")
    monkeypatch.setattr(tracks, "TRACK_CHUNK", SMALL_TRACK_CHUNK)
    many = getattr(tracks, writer)(traj, tmp_path / "many")
    assert one.read_bytes() == many.read_bytes()
    body = [ln for ln in one.read_text().splitlines() if not ln.startswith("#")]
    assert len(body) == 50 - 4


def test_text_tables_written_again_in_a_forked_child(tmp_path):
    """A child forked after a long table was written (a campaign worker, a figure helper) writes the same bytes
    with the kernels the parent loaded (no wait on anything of the parent's: its alarm would end it)."""
    import os
    import signal

    from fgnav.io import textout

    cols = [np.arange(3 * textout.CHUNK_ROWS + 5) * 0.1, np.arange(3 * textout.CHUNK_ROWS + 5)]
    with open(tmp_path / "parent.txt", "w") as f:
        textout.write_text_table(f, cols, " ")
    pid = os.fork()
    if pid == 0:   # the child: write, then leave without running the parent's test machinery
        signal.alarm(60)
        try:
            with open(tmp_path / "child.txt", "w") as f:
                textout.write_text_table(f, cols, " ")
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert (tmp_path / "child.txt").read_bytes() == (tmp_path / "parent.txt").read_bytes()


def _rough_traj(n=400, seed=4):
    """Negative coordinates and velocities, every attitude quadrant (roll ±180, pitch near ±90, heading across
    0/360), GPS times at full-rate steps."""
    rng = np.random.default_rng(seed)
    t = 1391385724.005 + np.arange(n) * 0.005
    return pd.DataFrame({S.T: t, S.LAT: -33.8 + 1e-4 * rng.normal(size=n), S.LON: -70.6 + 1e-4 * rng.normal(size=n),
                         S.H: -12.0 + rng.normal(size=n), "vel_north_mps": rng.normal(size=n) * 20,
                         "vel_east_mps": -rng.random(n) * 1e-9, "vel_up_mps": rng.normal(size=n),
                         "roll_deg": rng.uniform(-180, 180, n), "pitch_deg": rng.uniform(-89.9, 89.9, n),
                         "heading_deg": rng.uniform(0, 360, n)})


def test_nav_reads_back_to_its_stated_decimals_and_the_time_bit_for_bit(tmp_path):
    """.nav in fixed decimals (kfgins.NAV_DECIMALS): lat/lon within 0.5e-12 deg, the rest within 0.5e-9; the GPS
    seconds week · 604800 + sow read back to the same double; heading as yaw in (-180, 180]."""
    traj = _rough_traj()
    back = kfgins.read_kfgins_nav(tracks.write_nav(traj, tmp_path / "s.nav"))
    assert np.array_equal(back[S.T].to_numpy(), traj[S.T].to_numpy())
    for c, d in [(S.LAT, 12), (S.LON, 12), (S.H, 9), *((c, 9) for c in S.VEL + S.ATT[:2])]:
        assert np.max(np.abs(back[c] - traj[c])) <= 0.5 * 10.0**-d + 1e-13, c
    dh = np.mod(back[S.ATT[2]] - traj[S.ATT[2]] + 180.0, 360.0) - 180.0
    assert np.max(np.abs(dh)) <= 0.5e-9 + 1e-12


def test_tum_reads_back_to_its_stated_decimals_and_the_quaternion_is_the_rotation_matrix_one(tmp_path):
    """TUM in fixed decimals (tracks.TUM_DECIMALS): time bit for bit, ENU to 0.5 µm, the quaternion (from the
    half-angles) within 0.5e-9 of R_to_quat(R_enu_ned · R_ned_b · R_frd_flu); the origin line reads as numbers."""
    from fgnav.frames import R_ENU_NED, ecef_to_enu, lla_to_ecef
    from fgnav.rotations import R_to_quat, euler_to_R

    traj = _rough_traj()
    p = tracks.write_tum(traj, tmp_path / "s.tum")
    first = p.read_text().splitlines()[0].split()
    assert first[:5] == ["#", "origin", "lat_deg", "lon_deg", "h_m"]
    assert [float(v) for v in first[5:]] == [traj[S.LAT][0], traj[S.LON][0], traj[S.H][0]]
    x = np.loadtxt(p)
    assert np.array_equal(x[:, 0], traj[S.T].to_numpy())
    ref = tuple(np.radians([traj[S.LAT][0], traj[S.LON][0]])) + (traj[S.H][0],)
    enu = ecef_to_enu(lla_to_ecef(np.radians(traj[S.LAT]), np.radians(traj[S.LON]), traj[S.H].to_numpy()), ref)
    assert np.max(np.abs(x[:, 1:4] - enu)) <= 0.5e-6 + 1e-9
    att = np.radians(traj[S.ATT].to_numpy())
    q = R_to_quat(R_ENU_NED @ euler_to_R(att[:, 0], att[:, 1], att[:, 2]) @ tracks.R_FRD_FLU)
    assert np.max(np.abs(x[:, 4:8] - q[:, [1, 2, 3, 0]])) <= 0.5e-9 + 1e-12
