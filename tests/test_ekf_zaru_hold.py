"""EKF standstill attitude model (``ekf.zaru_hold_attitude``) on a simulated phone drive, filter and RTS smoother.

At rest R_e_b is constant, but a free EKF integrates the gyro noise into the attitude between the stop's epochs (the
ZARU observes only the bias): a Moto-X-grade gyro (N = 0.01 rad/s/√Hz) turns the heading by N √Δt ≈ 0.57 deg per
1-s epoch. With the option, a segment between two ZARU epochs that the stillness detector flags is propagated with
the known body rate (Earth rate, Groves 2013 §15.3.3) and the attitude process noise of a stop, so the filter's
heading moves only by the updates' corrections, and the Φ and Q the RTS pass uses are the ones the filter used: the
smoothed heading is constant over the stop and not worse than the filter's there.
"""

from __future__ import annotations

import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends.ekf import filter_and_smoother
from fgnav.config import config_from_dict
from fgnav.pipeline import prepare

from phone_synth import phone_sim

PHONE_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "hguide-motox.toml"
#: heading random walk per 1-s epoch of the phone gyro: N √Δt [deg]
STEP_RW_DEG = np.rad2deg(0.01 * np.sqrt(1.0))
#: without the option the RMS filter heading step at rest is at least this fraction of the random walk (0.62-0.71 deg
#: on seeds 3, 5, 7 of the sim drive) ...
NO_HOLD_MIN_FRACTION = 0.9
#: ... and with it at most this fraction: what is left are the updates' corrections (0.29-0.35 deg)
HOLD_MAX_FRACTION = 0.65
#: truth speed below which an epoch counts as at rest [m/s]
REST_SPEED_MPS = 0.01
#: epochs of a stop before the detector flags it: its window (zupt_window_s = 2 s) and the window before it that the
#: change test compares with [epochs of 1 s]
DETECTOR_LAG_EPOCHS = 4
#: the smoothed heading may step between consecutive epochs of a stop by 3 sigma of the stop's attitude process
#: noise, zaru_sigma_radps (1e-4 rad/s) × Δt (1 s) [deg]; the old reset of the nominal attitude outside the Kalman
#: equations left 0.05-0.09 deg steps there, the free filter 1.1-1.6 deg
CONTINUITY_TOL_DEG = 3.0 * np.rad2deg(1e-4 * 1.0)
#: the stop's smoothed heading RMS (pooled over the seeds) is at most this multiple of the filter's
SMOOTHER_NOT_WORSE = 1.0
SEEDS = (3, 5, 7)


def _run(data, hold: bool) -> dict:
    """Filter and smoother on ``data`` with the phone config; heading errors [deg] and truth speed at the epochs."""
    cfg_d = tomllib.loads(PHONE_CONFIG.read_text())
    cfg_d["backend"] = "ekf-rts"
    cfg_d["ekf"]["zaru_hold_attitude"] = hold
    cfg_d["evaluation"] = {"figures": False}
    cfg = config_from_dict(cfg_d, str(PHONE_CONFIG))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prepared, _ = prepare(data, cfg)
        fwd, smo = filter_and_smoother(prepared, cfg, progress=False)
    tr = prepared.truth
    tt = tr[S.T].to_numpy(float)
    heading_true = np.unwrap(np.deg2rad(tr[S.ATT[2]].to_numpy(float)))
    out = {"counts": fwd.info["update_counts"]}
    for name, sol in (("ekf", fwd), ("ekf-rts", smo)):
        t = sol.traj[S.T].to_numpy(float)
        d = np.deg2rad(sol.traj[S.ATT[2]].to_numpy(float)) - np.interp(t, tt, heading_true)
        out[name] = np.rad2deg(np.angle(np.exp(1j * d)))
        out["t"] = t
    out["speed"] = np.interp(out["t"], tt, np.hypot(tr[S.VEL[0]], tr[S.VEL[1]]).to_numpy(float))
    return out


def _filter_steps_at_rest(r: dict) -> np.ndarray:
    rest = r["speed"] < REST_SPEED_MPS
    pairs = rest[1:] & rest[:-1] & (np.diff(r["t"]) < 1.5)
    return np.diff(np.unwrap(np.deg2rad(r["ekf"])))[pairs] / np.deg2rad(1.0)


def _mid_drive_stop(r: dict) -> slice:
    """Epochs of the first stop that is followed by motion, without the detector's lag at its start."""
    rest = (r["speed"] < REST_SPEED_MPS).astype(int)
    edges = np.flatnonzero(np.diff(np.r_[0, rest, 0]))
    a, b = next((a, b) for a, b in zip(edges[::2], edges[1::2]) if b < rest.size)
    return slice(a + DETECTOR_LAG_EPOCHS, b)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for seed in SEEDS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = phone_sim(seed=seed)
        out[seed, True] = _run(data, hold=True)
        if seed == SEEDS[0]:
            out[seed, False] = _run(data, hold=False)
    return out


def test_hold_keeps_the_filter_heading_at_rest(runs):
    free, held = runs[SEEDS[0], False], runs[SEEDS[0], True]
    steps_free, steps_held = _filter_steps_at_rest(free), _filter_steps_at_rest(held)
    assert steps_free.size > 50 and steps_held.size == steps_free.size
    assert "zaru_rest_propagated" not in free["counts"]
    assert held["counts"]["zaru_rest_propagated"] > 50
    assert np.sqrt(np.mean(steps_free**2)) >= NO_HOLD_MIN_FRACTION * STEP_RW_DEG
    assert np.sqrt(np.mean(steps_held**2)) <= HOLD_MAX_FRACTION * STEP_RW_DEG


def test_smoothed_heading_over_a_stop_is_continuous_and_not_worse_than_the_filter(runs):
    sq_f, sq_s, n = 0.0, 0.0, 0
    for seed in SEEDS:
        r = runs[seed, True]
        stop = _mid_drive_stop(r)
        e_f, e_s = r["ekf"][stop], r["ekf-rts"][stop]
        assert e_s.size >= 10, seed
        assert np.abs(np.diff(e_s)).max() <= CONTINUITY_TOL_DEG, seed
        sq_f += float(np.sum(e_f**2))
        sq_s += float(np.sum(e_s**2))
        n += e_s.size
    assert np.sqrt(sq_s / n) <= SMOOTHER_NOT_WORSE * np.sqrt(sq_f / n)


def test_free_filter_smoothed_heading_is_not_continuous_at_rest(runs):
    """The continuity tolerance separates the models: without the option the smoothed heading follows the gyro
    noise the filter integrated during the stop."""
    r = runs[SEEDS[0], False]
    assert np.abs(np.diff(r["ekf-rts"][_mid_drive_stop(r)])).max() > 10 * CONTINUITY_TOL_DEG


#: a creeping car (speed 0.5 ± 1.5 m/s, forward and back, constant heading) looks still to the detector but most of
#: its ZUPTs fail the gate; a rest segment may only follow an epoch whose standstill the gate confirmed. A hold that
#: ignored the gate gave 22-56 deg heading RMS on this drive; a correct one stays at the free filter's level (0.2 deg)
#: within this margin [deg], a tenth of the phone gyro's heading random walk over a minute
CREEP_HEADING_MARGIN_DEG = 0.5


def test_no_rest_propagation_while_creeping_with_rejected_zupts():
    from dataclasses import replace

    from test_graph_sim import TACTICAL, simulate_drive, truth_errors

    from fgnav.backends import get_backend
    from fgnav.config import Config

    data = simulate_drive(duration_s=120.0, seed=3, v_cruise_mps=0.5, turn_amp_rad=0.0)
    rms = {}
    for hold in (False, True):
        cfg = Config(backend="ekf", imu=TACTICAL)
        cfg = replace(cfg, aiding=replace(cfg.aiding, constraints=replace(cfg.aiding.constraints, zaru=True)),
                      ekf=replace(cfg.ekf, zaru_hold_attitude=hold))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = get_backend("ekf")(data, cfg, False)
        # parked t_static_s = 20 s, then the 12-s speed ramp of test_graph_sim._profile
        moving = sol.traj[S.T].to_numpy() > data.imu[S.T].iloc[0] + 20.0 + 12.0
        rms[hold] = float(np.sqrt(np.mean(truth_errors(sol.traj, data.truth).heading[moving] ** 2)))
        if hold:
            assert sol.info["update_counts"].get("zupt_imu_still_rejected", 0) > 0   # the case under test occurs
    assert rms[True] <= rms[False] + CREEP_HEADING_MARGIN_DEG
