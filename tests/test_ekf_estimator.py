"""The EKF behind the step API (fgnav.backends.ekf.EkfEstimator): driven epoch by epoch through
fgnav.backends.api.Driver, its rows are exactly the batch run's trajectory, with and without a re-initialisation."""

from __future__ import annotations

import warnings

import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.backends.api import Driver, Estimator
from fgnav.backends.ekf import DivergenceWarning, EkfEstimator, filter_and_smoother, run
from fgnav.config import Config, replace
from fgnav.ins.alignment import align
from fgnav.sim import faults as F
from test_graph_sim import TACTICAL, simulate_drive

#: an IMU gap longer than REINIT_GAP_S while moving (after simulate_drive's 20 s standstill) [s]
GAP_START_S, GAP_S = 1060.0, 3.0


@pytest.fixture(scope="module")
def drives():
    clean = simulate_drive(duration_s=120.0, seed=11)
    gapped, _ = F.imu_dropout(clean, GAP_START_S, duration_s=GAP_S)
    return {"clean": clean, "imu-gap": gapped}


def _stepped_rows(data, cfg) -> tuple[pd.DataFrame, dict]:
    """Concatenated rows of an EkfEstimator driven step by step, and the finished solutions."""
    est = EkfEstimator(data, cfg)
    assert isinstance(est, Estimator)
    driver = Driver(est, align(data, cfg), rows=True)
    parts = [step.rows for step in driver if len(step.rows)]
    return pd.concat(parts, ignore_index=True), driver.finish()


@pytest.mark.parametrize("case", ["clean", "imu-gap"])
@pytest.mark.parametrize("output", ["gnss", "imu"])
def test_stepped_rows_equal_the_batch_trajectory(drives, case, output):
    """Bit for bit: the rows the estimator hands out as it goes are the rows ``run`` returns at the end."""
    cfg = Config(backend="ekf", imu=TACTICAL)
    cfg = replace(cfg, ekf=replace(cfg.ekf, output=output))
    data = drives[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DivergenceWarning)
        rows, sols = _stepped_rows(data, cfg)
        batch = run(data, cfg, False)
    if case == "imu-gap":
        assert batch.info["reinitialisations"] == 1
    if output == "imu":
        assert len(batch.traj) > 50 * len(data.gnss)     # IMU rate, not epochs
    pd.testing.assert_frame_equal(rows[S.SOLUTION_COLUMNS], batch.traj[S.SOLUTION_COLUMNS], check_exact=True)
    pd.testing.assert_frame_equal(sols["ekf"].traj, batch.traj, check_exact=True)
    assert not sols["ekf"].info.get("partial", False)


def test_rts_estimator_finishes_with_both_solutions(drives):
    data = drives["clean"]
    cfg = Config(backend="ekf-rts", imu=TACTICAL)
    est = EkfEstimator(data, cfg, rts=True)
    driver = Driver(est, align(data, cfg), rows=False)
    assert all(step.rows is None for step in driver)
    sols = driver.finish()
    assert set(sols) == {"ekf", "ekf-rts"}
    fwd, smoothed = filter_and_smoother(data, cfg, False)
    pd.testing.assert_frame_equal(sols["ekf"].traj, fwd.traj, check_exact=True)
    pd.testing.assert_frame_equal(sols["ekf-rts"].traj, smoothed.traj, check_exact=True)
    assert est.stream_info["measurement_counts"] == fwd.info["measurement_counts"]


#: a store window far shorter than the drive and than one GNSS interval of IMU rows (moves and grows often)
SMALL_WINDOW_ROWS = 37
#: estimates() is asked for rows only every this many epochs (its rows are then partly converted already)
ROWS_EVERY_EPOCHS = 7


@pytest.mark.parametrize("case", ["clean", "imu-gap"])
def test_imu_output_window_does_not_change_the_rows(drives, case, monkeypatch):
    """``ekf.output = "imu"`` keeps a moving window of store rows (fgnav.backends.ekf.imu_output): with a tiny
    window, and rows asked for only now and then, the rows are bit for bit those of the default window."""
    from fgnav.backends.ekf import imu_output

    cfg = Config(backend="ekf", imu=TACTICAL)
    cfg = replace(cfg, ekf=replace(cfg.ekf, output="imu"))
    data = drives[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DivergenceWarning)
        batch = run(data, cfg, False)
        monkeypatch.setattr(imu_output, "WINDOW_ROWS", SMALL_WINDOW_ROWS)
        est = EkfEstimator(data, cfg)
        est.start(align(data, cfg))
        parts, k = [est.estimates()], 0
        while (ep := est.next_epoch()) is not None:
            est.push(ep)
            k += 1
            if k % ROWS_EVERY_EPOCHS == 0:
                parts.append(est.estimates())
        parts.append(est.estimates())
        small = est.finish()["ekf"]
    assert est._imu_out.window > SMALL_WINDOW_ROWS                 # a segment longer than the window grew it
    rows = pd.concat([p for p in parts if len(p)], ignore_index=True)
    pd.testing.assert_frame_equal(small.traj, batch.traj, check_exact=True)
    pd.testing.assert_frame_equal(rows[S.SOLUTION_COLUMNS], batch.traj[S.SOLUTION_COLUMNS], check_exact=True)
