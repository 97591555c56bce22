"""fgnav.replay: the causal message stream, the epoch gating, and replayed output == batch filtered output.

Data: a 300 s simulated car drive (``sim-noise-free`` config, :func:`fgnav.datasets.synthetic.load_sim`, seed 1:
120 s standstill, then a figure-8) with one injected 30 s GNSS outage, so that the stream has GNSS epochs,
ZUPTs and constraint-grid (NHC) epochs.
"""

from __future__ import annotations

import dataclasses
import json
import threading
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fgnav import replay as R
from fgnav.backends import get_backend, get_estimator_factory
from fgnav import schema as S
from fgnav.constants import DEG
from fgnav.datasets import load_dataset
from fgnav.frames import lla_to_ecef
from fgnav.ins.alignment import align
from fgnav.models.stream import iter_epochs
from fgnav.pipeline import get_config

DURATION_S = 300.0
#: the replay runs the same computation as the batch run: differences are round-off at most
ATOL_POS_M = 1e-6        # 1 µm
ATOL_VEL_MPS = 1e-9
ATOL_ATT_DEG = 1e-9
RTOL_SIGMA = 1e-9
#: position sigmas carry the consider term (fgnav.backends.consider), whose fix residuals the replay computes on
#: its live rows and the run on its whole trajectory: the same to rounding (≈ 1e-9 m on the residuals)
ATOL_CONSIDER_SIGMA_M = 1e-7
#: statistical tolerance of a mean of exponential draws, in standard errors
N_SIGMA = 4.0


@pytest.fixture(scope="module")
def drive():
    cfg = get_config("sim-noise-free", "isam2")
    dc = replace(cfg.dataset, options={**cfg.dataset.options, "duration_s": DURATION_S})
    cfg = replace(cfg, dataset=dc, graph=replace(cfg.graph, smoothed_output=False))
    data = load_dataset(dc)
    t_align = align(data, cfg).t_s
    data.outages = [(t_align + 40.0, t_align + 70.0)]
    return cfg, data


@pytest.fixture(scope="module")
def batch_isam2(drive):
    cfg, data = drive
    return get_backend("isam2")(data, cfg, False)      # what fgnav run gives (position sigmas with the consider term)


def _estimates(out):
    assert out[-1]["type"] == "summary"
    return pd.DataFrame([o for o in out if o["type"] == "estimate"]), out[-1]


def assert_same_trajectory(replayed: pd.DataFrame, batch: pd.DataFrame) -> None:
    assert len(replayed) == len(batch)
    np.testing.assert_array_equal(replayed[S.T].to_numpy(float), batch[S.T].to_numpy(float))
    p_r = lla_to_ecef(replayed[S.LAT].to_numpy(float) * DEG, replayed[S.LON].to_numpy(float) * DEG,
                      replayed[S.H].to_numpy(float))
    p_b = lla_to_ecef(batch[S.LAT].to_numpy(float) * DEG, batch[S.LON].to_numpy(float) * DEG,
                      batch[S.H].to_numpy(float))
    np.testing.assert_allclose(p_r, p_b, rtol=0, atol=ATOL_POS_M)
    np.testing.assert_allclose(replayed[S.VEL].to_numpy(float), batch[S.VEL].to_numpy(float), rtol=0,
                               atol=ATOL_VEL_MPS)
    d_att = replayed[S.ATT].to_numpy(float) - batch[S.ATT].to_numpy(float)
    np.testing.assert_allclose((d_att + 180.0) % 360.0 - 180.0, 0.0, rtol=0, atol=ATOL_ATT_DEG)
    sig = S.VEL_SIGMA + S.ATT_SIGMA
    np.testing.assert_allclose(replayed[sig].to_numpy(float), batch[sig].to_numpy(float), rtol=RTOL_SIGMA, atol=0)
    np.testing.assert_allclose(replayed[S.POS_SIGMA].to_numpy(float), batch[S.POS_SIGMA].to_numpy(float),
                               rtol=RTOL_SIGMA, atol=ATOL_CONSIDER_SIGMA_M)


# --- the message stream ------------------------------------------------------------------------------------------

def test_messages_come_in_arrival_order_with_the_modelled_gnss_latency(drive):
    _, data = drive
    lat = R.LatencyModel(gnss_delay_s=0.15, gnss_jitter_s=0.3, max_delay_s=0.6, in_order=True, seed=7)
    st = R.message_stream(data, lat)
    msgs = list(st.messages())
    assert len(msgs) == st.n_messages == len(data.imu) + len(data.gnss_available())
    arrivals = np.array([m[0] for m in msgs])
    assert np.all(np.diff(arrivals) >= 0)
    delay = st.gnss_arrival_s - st.gnss_t_s
    assert delay.min() >= lat.gnss_delay_s
    assert np.all(np.diff(st.gnss_arrival_s) >= 0)                     # in order: no fix overtakes another
    np.testing.assert_array_equal(st.gnss_dropped, delay > lat.max_delay_s)
    assert 0 < st.gnss_dropped.sum() < st.gnss_t_s.size
    # fixes inside the outage are never sent
    t0, t1 = data.outages[0]
    assert not np.any((st.gnss_t_s >= t0) & (st.gnss_t_s < t1))
    # seeded: the same seed gives the same arrivals, another seed others
    np.testing.assert_array_equal(R.message_stream(data, lat).gnss_arrival_s, st.gnss_arrival_s)
    other = R.message_stream(data, replace(lat, seed=8)).gnss_arrival_s
    assert not np.array_equal(other, st.gnss_arrival_s)


def test_jitter_is_exponential_with_the_configured_mean(drive):
    _, data = drive
    jitter_s = 0.2
    st = R.message_stream(data, R.LatencyModel(gnss_delay_s=0.1, gnss_jitter_s=jitter_s, max_delay_s=10.0,
                                               in_order=False, seed=3))
    extra = st.gnss_arrival_s - st.gnss_t_s - 0.1
    assert extra.min() >= 0
    # exponential: mean = std = jitter_s
    assert abs(extra.mean() - jitter_s) < N_SIGMA * jitter_s / np.sqrt(extra.size)
    assert not st.gnss_dropped.any()


def test_a_zero_latency_model_delivers_at_the_stamps(drive):
    _, data = drive
    st = R.message_stream(data, R.LatencyModel(gnss_delay_s=0.0, max_delay_s=0.0))
    np.testing.assert_array_equal(st.gnss_arrival_s, st.gnss_t_s)
    np.testing.assert_array_equal(st.imu_arrival_s, data.imu[S.T].to_numpy(float))
    assert not st.gnss_dropped.any()


@pytest.mark.parametrize("kwargs, match", [({"gnss_delay_s": -0.1}, "gnss_delay_s"),
                                           ({"max_delay_s": float("nan")}, "max_delay_s"),
                                           ({"gnss_jitter_s": float("inf")}, "gnss_jitter_s")])
def test_bad_latency_models_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        R.LatencyModel(**kwargs)


# --- causality ---------------------------------------------------------------------------------------------------

def _same_epoch(a, b) -> bool:
    if (a.t_s, a.gnss, a.outage, a.still) != (b.t_s, b.gnss, b.outage, b.still):
        return False
    for f in ("t_s", "dt_s", "gyro_radps", "acc_mps2", "rows"):
        if not np.array_equal(getattr(a.segment, f), getattr(b.segment, f)):
            return False
    if [type(m) for m in a.measurements] != [type(m) for m in b.measurements]:
        return False
    for ma, mb in zip(a.measurements, b.measurements):
        for f in dataclasses.fields(ma):
            va, vb = getattr(ma, f.name), getattr(mb, f.name)
            if not np.array_equal(np.asarray(va), np.asarray(vb)):
                return False
    return True


def _arrived(data, st: R.MessageStream, t_clock_s: float):
    """The dataset made of the messages that arrived by ``t_clock_s`` (dropped fixes excluded)."""
    imu = data.imu.loc[st.imu_arrival_s <= t_clock_s].reset_index(drop=True)
    ok = (st.gnss_arrival_s <= t_clock_s) & ~st.gnss_dropped
    gnss = data.gnss.loc[st.gnss_rows[ok]].reset_index(drop=True)
    return replace(data, imu=imu, gnss=gnss)


@pytest.mark.parametrize("in_order", [True, False])
def test_every_epoch_can_be_built_from_the_messages_arrived_by_its_ready_time(drive, in_order):
    """Causality of the epoch stream as gated by the replay: cut the logs at an epoch's ready time; the stream
    built from the cut logs reproduces every epoch released by then, exactly."""
    cfg, data = drive
    lat = R.LatencyModel(gnss_delay_s=0.2, gnss_jitter_s=0.3, max_delay_s=0.8, in_order=in_order, seed=11)
    st = R.message_stream(data, lat)
    delivered = st.delivered(data)
    initial = align(delivered, cfg)
    full = list(iter_epochs(delivered, cfg, initial.t_s))
    slot = 1.0 / cfg.aiding.constraints.rate_hz
    ready = np.maximum.accumulate([R.epoch_ready_time(st, ep, slot) for ep in full])
    grid = [i for i, ep in enumerate(full) if not ep.gnss]
    assert len(grid) >= 20                                   # the outage's constraint epochs are exercised
    checks = sorted({min(i, len(full) - 1) for i in (0, 1, grid[0], grid[0] - 1, grid[len(grid) // 2], grid[-1],
                                                      grid[-1] + 1, len(full) // 3, len(full) - 2)})
    for n in checks:
        cut = _arrived(data, st, float(ready[n]))
        partial = list(iter_epochs(cut, cfg, initial.t_s))
        assert len(partial) >= n + 1, f"epoch {n} (t = {full[n].t_s:.3f}) cannot be built by its ready time"
        for i in range(n + 1):
            assert _same_epoch(partial[i], full[i]), f"epoch {i} differs when the logs are cut at epoch {n}'s ready time"


def test_the_epoch_waits_for_its_fix_and_for_the_slot_lookahead(drive):
    cfg, data = drive
    lat = R.LatencyModel(gnss_delay_s=0.25, max_delay_s=0.5, in_order=False)
    st = R.message_stream(data, lat)
    initial = align(data, cfg)
    slot = 1.0 / cfg.aiding.constraints.rate_hz
    for ep in iter_epochs(data, cfg, initial.t_s):
        r = R.epoch_ready_time(st, ep, slot)
        if ep.gnss:
            # not in order: an earlier fix could still be on its way until t + max_delay
            assert r == pytest.approx(ep.t_s + lat.max_delay_s, abs=1e-9)
        elif ep.t_s >= data.imu[S.T].iloc[-1] - 1e-6:
            assert r == st.end_of_stream_s               # the epoch closing the IMU data: when the log ends
        else:
            assert r == pytest.approx(ep.t_s + slot + lat.max_delay_s, abs=1e-5)


def test_alignment_uses_only_the_data_arrived_by_its_ready_time(drive):
    cfg, data = drive
    st = R.message_stream(data, R.LatencyModel(gnss_delay_s=0.3))
    full = align(data, cfg)
    t_ready = R.alignment_ready_time(st, data, full)
    assert t_ready >= full.info["alignment_fix_time_s"] + 0.3
    cut = align(_arrived(data, st, t_ready), cfg)
    assert cut.t_s == full.t_s
    for f in ("lat_rad", "lon_rad", "h_m", "vel_ned_mps", "R_ned_b", "gyro_bias_radps", "acc_bias_mps2",
              "sigma_att_rad"):
        np.testing.assert_array_equal(getattr(cut, f), getattr(full, f), err_msg=f)


# --- replay == batch ---------------------------------------------------------------------------------------------

def test_replayed_isam2_equals_the_batch_filtered_output(drive, batch_isam2):
    cfg, data = drive
    lat = R.LatencyModel(gnss_delay_s=0.1, gnss_jitter_s=0.2, max_delay_s=3.0, seed=5)
    est, summary = _estimates(list(R.replay(cfg, "isam2", data=data, latency=lat)))
    assert summary["messages"]["gnss_dropped"] == 0
    assert_same_trajectory(est, batch_isam2.traj)
    # emitted after the data they use, in order
    st = R.message_stream(data, lat)
    assert np.all(np.diff(est["emitted_s"].to_numpy()) >= 0)
    for _, row in est[est["gnss"]].iterrows():
        assert row["emitted_s"] > st.fix_arrival(row["epoch_t_s"])
    assert (est.loc[est["gnss"], "latency_s"] >= lat.gnss_delay_s).all()
    assert (est["latency_s"] > 0).all()
    assert summary["latency_s"]["p50"] >= lat.gnss_delay_s
    assert summary["n_estimates"] == len(est)


def test_replayed_isam2_imu_rate_output_equals_the_batch_filtered_output(drive):
    """graph.output = "imu": the replay emits the keyframes and the IMU rows between them with their propagated
    sigmas, exactly the rows of the run (sigmas finite on every row)."""
    cfg, data = drive
    cfg = replace(cfg, graph=replace(cfg.graph, output="imu"))
    lat = R.LatencyModel(gnss_delay_s=0.1, gnss_jitter_s=0.2, max_delay_s=3.0, seed=5)
    est, _ = _estimates(list(R.replay(cfg, "isam2", data=data, latency=lat)))
    batch = get_backend("isam2")(data, cfg, False).traj
    assert len(batch) > 10 * len(data.gnss)          # IMU rate, not keyframes only
    assert_same_trajectory(est, batch)
    sig = S.POS_SIGMA + S.VEL_SIGMA + S.ATT_SIGMA
    assert np.isfinite(est[sig].to_numpy(float)).all() and (est[sig].to_numpy(float) > 0).all()


@pytest.mark.parametrize("output", ["gnss", "imu"])
def test_replayed_ekf_equals_the_batch_filtered_output(drive, output):
    cfg, data = drive
    cfg = replace(cfg, backend="ekf", ekf=replace(cfg.ekf, output=output))
    lat = R.LatencyModel(gnss_delay_s=0.1, gnss_jitter_s=0.2, max_delay_s=3.0, seed=5)
    est, summary = _estimates(list(R.replay(cfg, "ekf", data=data, latency=lat)))
    assert summary["messages"]["gnss_dropped"] == 0
    assert_same_trajectory(est, get_backend("ekf")(data, cfg, False).traj)
    assert "ekf_installation_pass" not in summary["backend_look_ahead"]
    cc = cfg.aiding.constraints
    passing = replace(cfg, ekf=replace(cfg.ekf, installation_calibration="pass"),
                      aiding=replace(cfg.aiding, constraints=replace(cc, nhc=True, estimate_mounting=True)))
    assert "ekf_installation_pass" in R.backend_lookahead(passing, "ekf")
    assert np.all(np.diff(est["emitted_s"].to_numpy()) >= 0)
    assert (est.loc[est["gnss"], "latency_s"] >= lat.gnss_delay_s).all()


def test_fixes_later_than_the_maximum_delay_are_dropped_and_the_rest_used(drive):
    cfg, data = drive
    lat = R.LatencyModel(gnss_delay_s=0.1, gnss_jitter_s=0.25, max_delay_s=0.5, in_order=False, seed=2)
    # the documented model: delay + exponential jitter, dropped beyond max_delay
    rng = np.random.default_rng(2)
    n_avail = len(data.gnss_available())
    extra = 0.1 + rng.exponential(0.25, n_avail)
    n_dropped = int((extra > 0.5).sum())
    assert n_dropped > 0
    est, summary = _estimates(list(R.replay(cfg, "isam2", data=data, latency=lat)))
    assert summary["messages"]["gnss_dropped"] == n_dropped
    assert summary["messages"]["gnss_used"] == n_avail - n_dropped
    delivered = R.message_stream(data, lat).delivered(data)
    assert len(delivered.gnss) == len(data.gnss) - n_dropped
    assert_same_trajectory(est, get_backend("isam2")(delivered, cfg, False).traj)


def test_paced_replay_follows_the_wall_clock(drive, batch_isam2):
    cfg, data = drive
    speed = 2000.0
    est, summary = _estimates(list(R.replay(cfg, "isam2", data=data, speed=speed,
                                            latency=R.LatencyModel(gnss_delay_s=0.1))))
    assert_same_trajectory(est, batch_isam2.traj)
    t0 = data.imu[S.T].iloc[0]
    # the last estimate cannot be emitted before its data arrived at `speed` × real time
    assert summary["wall_time_s"] >= (est["epoch_t_s"].iloc[-1] - t0) / speed
    assert (est["latency_s"] > 0).all()


def test_stopping_early_leaves_no_thread_behind(drive):
    cfg, data = drive
    n_threads = threading.active_count()
    gen = R.replay(cfg, "isam2", data=data)
    first = [next(gen) for _ in range(3)]
    assert all(d["type"] == "estimate" for d in first)
    gen.close()
    assert threading.active_count() <= n_threads     # the estimator runs in the caller's thread


class _FailingEstimator:
    """A real estimator whose 6th push raises (a backend failure in the middle of a replay)."""

    def __init__(self, est):
        self.est, self.name, self.n = est, est.name, 0

    def __getattr__(self, item):
        return getattr(self.est, item)

    def push(self, epoch):
        self.n += 1
        if self.n == 6:
            raise RuntimeError("solver exploded")
        self.est.push(epoch)


def test_a_backend_failure_is_reported(drive):
    cfg, data = drive
    factory = get_estimator_factory("isam2")
    with pytest.raises(R.ReplayError, match="RuntimeError: solver exploded"):
        list(R.replay(cfg, "isam2", data=data, estimator_factory=lambda d, c, i: _FailingEstimator(factory(d, c, i))))


@pytest.mark.parametrize("kwargs, match", [({"backend": "batch"}, "does not run online"),
                                           ({"speed": 0.0}, "speed must be > 0")])
def test_bad_replay_arguments_are_rejected(drive, kwargs, match):
    cfg, data = drive
    with pytest.raises(ValueError, match=match):
        next(R.replay(cfg, data=data, **{"backend": "isam2", **kwargs}))


def test_preprocessing_is_applied_as_in_batch_and_its_look_ahead_reported(drive):
    from fgnav.preprocess.apply import prepare

    cfg, data = drive
    pc = cfg.preprocess
    cfg = replace(cfg, preprocess=replace(pc, denoise=replace(pc.denoise, enabled=True, variant="causal", level=2)))
    assert set(R.preprocess_lookahead(cfg)) == {"denoise"}
    with pytest.warns(UserWarning, match="denoise"):
        est, summary = _estimates(list(R.replay(cfg, "isam2", data=data)))
    assert "denoise" in summary["preprocess"]["look_ahead"] and "denoise" in summary["preprocess"]["info"]
    prepared, _ = prepare(data, cfg)
    assert_same_trajectory(est, get_backend("isam2")(prepared, cfg, False).traj)


def test_fix_velocities_from_central_differences_wait_for_the_next_fix(drive):
    cfg, data = drive
    pc = cfg.preprocess
    assert "phone_gnss" in R.preprocess_lookahead(
        replace(cfg, preprocess=replace(pc, phone_gnss=replace(pc.phone_gnss, derive_velocity=True))))
    st = R.message_stream(data, R.LatencyModel(gnss_delay_s=0.2))
    slot = 1.0 / cfg.aiding.constraints.rate_hz
    fixes = [ep for ep in iter_epochs(data, cfg, align(data, cfg).t_s) if ep.gnss][:20]
    for ep, nxt in zip(fixes[:-1], fixes[1:]):
        assert R.epoch_ready_time(st, ep, slot) == pytest.approx(ep.t_s + 0.2, abs=1e-9)
        assert R.epoch_ready_time(st, ep, slot, next_fix=True) == pytest.approx(nxt.t_s + 0.2, abs=1e-9)


# --- command line ------------------------------------------------------------------------------------------------

def test_cli_replay_writes_json_lines_and_a_summary(tmp_path, capsys):
    from fgnav.cli import main

    toml = tmp_path / "short.toml"
    toml.write_text('backend = "isam2"\n[dataset]\nname = "sim-short"\nkind = "sim"\n'
                    'options = { seed = 1, duration_s = 200.0, imu_grade = "perfect", gnss_model = "perfect" }\n'
                    '[graph]\nsmoothed_output = false\n')
    out = tmp_path / "replay.jsonl"
    rc = main(["replay", str(toml), "--backend", "isam2", "--as-fast-as-possible", "--gnss-delay-s", "0.2",
               "--out", str(out)])
    assert rc == 0
    lines = [json.loads(s) for s in out.read_text().splitlines()]     # strict JSON: NaN would not parse
    assert lines[-1]["type"] == "summary"
    est = [d for d in lines if d["type"] == "estimate"]
    assert len(est) == lines[-1]["n_estimates"] > 50
    assert all(d["latency_s"] >= 0.2 for d in est if d["gnss"])
    assert "latency p50" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["replay", str(toml), "--speed", "2", "--as-fast-as-possible"])
    assert main(["replay", str(toml), "--backend", "isam2", "--gnss-delay-s", "-1"]) == 2
    assert "gnss_delay_s" in capsys.readouterr().err


def test_a_constraint_epoch_waits_until_no_fix_can_still_arrive_in_its_slot(drive):
    """The stream drops a constraint-grid epoch whose slot holds a fix (a one-slot look-ahead): a fix stamped
    inside the slot that arrives just within the maximum delay removes the epoch, so the replay may release the
    epoch only after that could no longer happen."""
    cfg, data = drive
    lat = R.LatencyModel(gnss_delay_s=0.1, max_delay_s=0.7, in_order=True)
    st = R.message_stream(data, lat)
    initial = align(data, cfg)
    slot = 1.0 / cfg.aiding.constraints.rate_hz
    epochs = list(iter_epochs(data, cfg, initial.t_s))
    ep = next(e for e in epochs if not e.gnss)            # first grid epoch (inside the outage)
    s = ep.t_s + 0.5 * slot                               # a possible fix inside its slot
    base = replace(data, gnss=data.gnss_available(), outages=[])
    row = data.gnss.iloc[[0]].copy()
    row[S.T] = s
    with_fix = replace(base, gnss=pd.concat([base.gnss, row]).sort_values(S.T).reset_index(drop=True))

    def has_grid_epoch(d):
        return any(abs(e.t_s - ep.t_s) < 1e-6 and not e.gnss for e in iter_epochs(d, cfg, initial.t_s))

    assert has_grid_epoch(base) and not has_grid_epoch(with_fix)
    assert R.epoch_ready_time(st, ep, slot) >= s + lat.max_delay_s


def test_a_stop_request_ends_the_replay_with_a_partial_summary(drive):
    from fgnav import runctl

    cfg, data = drive
    runctl.clear_stop()
    out = []
    try:
        for d in R.replay(cfg, "isam2", data=data):
            out.append(d)
            if len(out) == 10:
                runctl.request_stop()
    finally:
        runctl.clear_stop()
    est, summary = _estimates(out)
    assert summary["partial"] is True
    assert len(est) == summary["n_estimates"] and 10 <= len(est) < 20
    assert summary["last_epoch_t_s"] == est["epoch_t_s"].iloc[-1]
    assert not any(t.name == "fgnav-replay-backend" and t.is_alive() for t in threading.enumerate())
