"""The graph's causal pass behind the step API (:class:`fgnav.backends.graph.GraphEstimator`,
:mod:`fgnav.backends.api`): driven one epoch at a time by :class:`fgnav.backends.api.Driver`, its rows are the
filtered trajectory of :func:`fgnav.backends.graph.run_isam2`, exactly — with keyframe and IMU-rate output, and
across a re-initialisation after an IMU gap (the stream continues on the new chain)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.backends.api import Driver, Estimator
from fgnav.backends.graph import GraphEstimator, run_isam2
from fgnav.config import Config
from fgnav.sim import faults as F
from test_graph_sim import TACTICAL, simulate_drive

#: an IMU gap this long (> REINIT_GAP_S) 60 s into the simulated drive forces a re-initialisation
GAP_START_S, GAP_S = 1060.0, 3.0


def _cfg(output: str) -> Config:
    cfg = Config(backend="isam2", imu=TACTICAL)
    return replace(cfg, graph=replace(cfg.graph, output=output))


@pytest.fixture(scope="module")
def drives():
    clean = simulate_drive(duration_s=90.0, seed=3)
    gap, _ = F.imu_dropout(simulate_drive(duration_s=120.0, seed=11), GAP_START_S, duration_s=GAP_S)
    return {"clean": clean, "gap": gap}


@pytest.mark.parametrize("drive", ["clean", "gap"])
@pytest.mark.parametrize("output", ["keyframes", "imu"])
def test_stepped_rows_equal_the_filtered_trajectory(drives, drive, output):
    data, cfg = drives[drive], _cfg(output)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = run_isam2(data, cfg, progress=False)
        est = GraphEstimator(data, cfg, "isam2")
        assert isinstance(est, Estimator)
        driver = Driver(est, est.initial, rows=True)
        rows = [step.rows for step in driver if len(step.rows)]
        sols = driver.finish()
    assert set(sols) == {"isam2"} and sols["isam2"].smoothed is not None
    assert ref.info["reinitialisations"] == (1 if drive == "gap" else 0)
    stepped = pd.concat(rows, ignore_index=True)
    assert len(rows) > 10                      # many steps, not one block at the end
    filtered = ref.traj.drop(columns="valid")
    assert set(stepped.columns) == set(filtered.columns)   # Solution orders the columns as SOLUTION_COLUMNS
    # the keyframe-only columns (bias, scale factors) of IMU rows are carried forward from their keyframe, which
    # an earlier step may have returned: carried forward over the concatenated steps they are the run's
    extra = [c for c in stepped.columns if c not in S.SOLUTION_COLUMNS and c != "keyframe"]
    assert stepped.loc[0, extra].notna().all()
    stepped[extra] = stepped[extra].ffill()
    if "keyframe" in stepped:
        # a step that completed keyframes only returns them without the column (filtered_rows)
        stepped["keyframe"] = stepped["keyframe"].astype(object).where(stepped["keyframe"].notna(), True).astype(bool)
    pd.testing.assert_frame_equal(stepped[list(filtered.columns)], filtered, check_exact=True)
    pd.testing.assert_frame_equal(sols["isam2"].traj, ref.traj, check_exact=True)
    pd.testing.assert_frame_equal(sols["isam2"].smoothed.traj, ref.smoothed.traj, check_exact=True)
    assert est.stream_info == ref.info["stream"]


def test_unknown_method_is_an_error(drives):
    with pytest.raises(ValueError, match="method 'lm'"):
        GraphEstimator(drives["clean"], _cfg("keyframes"), "lm")
