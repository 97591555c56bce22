"""Graph divergence handling (issue 8): re-initialisation after an IMU gap too long to bridge starts a new,
disconnected chain; the whole-graph solve handles the disconnected chains (fgnav.backends.graph, *Divergence*)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from gtsam.symbol_shorthand import X

from fgnav import schema as S
from fgnav.backends.ekf import REINIT_GAP_S, DivergenceWarning
from fgnav.backends.graph import GraphNavigator, run_isam2
from fgnav.config import Config
from fgnav.sim import faults as F
from test_graph_sim import TACTICAL, simulate_drive, truth_errors

GAP_START_S = 1060.0               # moving (after the 20 s standstill of simulate_drive)
GAP_S = 3.0                        # > REINIT_GAP_S: too long to bridge
SIGMA_POS_H_M = 0.5                # simulate_drive's GNSS horizontal sigma (default)
#: back at GNSS level (3 σ_h of one fix) this long after the new alignment [s]
RECOVER_S = 20.0
GNSS_LEVEL_H_M = 3.0 * SIGMA_POS_H_M


@pytest.fixture(scope="module")
def gap_drive():
    data = simulate_drive(duration_s=120.0, seed=11)
    out, fault = F.imu_dropout(data, GAP_START_S, duration_s=GAP_S)
    assert fault.params["gap_s"] > REINIT_GAP_S
    return data, out, fault


def _cfg() -> Config:
    return Config(backend="isam2", imu=TACTICAL)


def test_imu_gap_starts_a_disconnected_chain(gap_drive):
    _, data, fault = gap_drive
    with pytest.warns(DivergenceWarning, match=r"IMU gap"):
        nav = GraphNavigator(data, _cfg())
        res = nav.run()
    assert len(nav.divergences) == 1 and "t_realigned_s" in nav.divergences[0]
    t_new = nav.divergences[0]["t_realigned_s"]
    assert t_new >= fault.t_end_s - 1e-6
    t_key = np.asarray(res.t_key)
    # no keyframe bridges more than REINIT_GAP_S into the gap before the new alignment; the new chain starts
    # exactly at the alignment time
    assert not np.any((t_key > fault.t_start_s + REINIT_GAP_S) & (t_key < t_new - 1e-6))
    assert "IMU gap of 3.01 s" in nav.divergences[0]["reason"]
    k0 = int(np.flatnonzero(np.isclose(t_key, t_new, atol=1e-6))[0])
    assert k0 in nav._chain_starts
    # no factor links a pose of the old chain to one of the new chain
    old = {X(k) for k in range(k0)}
    new = {X(k) for k in range(k0, t_key.size)}
    for i in range(res.graph.size()):
        keys = set(res.graph.at(i).keys())
        assert not (keys & old and keys & new), f"factor {i} crosses the cut"


def test_reinitialised_run_recovers_filtered_and_smoothed(gap_drive):
    clean, data, _ = gap_drive
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        sol = run_isam2(data, _cfg(), progress=False)
    assert sum(issubclass(x.category, DivergenceWarning) for x in w) == 1
    assert sol.info["reinitialisations"] == 1
    t_new = sol.info["divergences"][0]["t_realigned_s"]
    for s in (sol, sol.smoothed):
        df = s.traj
        assert "valid" in df
        vals = df[[S.LAT, S.LON, S.H, *S.VEL, *S.POS_SIGMA]].to_numpy()
        assert np.isfinite(vals).all(), s.backend
        e = truth_errors(df, clean.truth)
        after = df[S.T].to_numpy() >= t_new + RECOVER_S
        assert after.sum() > 20
        eh = np.hypot(e["pos_n"].to_numpy(), e["pos_e"].to_numpy())[after]
        assert eh.max() < GNSS_LEVEL_H_M, f"{s.backend}: {eh.max():.2f} m after the re-initialisation"


def test_clean_drive_is_not_reinitialised(gap_drive):
    clean, _, _ = gap_drive
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        sol = run_isam2(clean, replace(_cfg(), graph=replace(_cfg().graph, smoothed_output=False)), progress=False)
    assert not any(issubclass(x.category, DivergenceWarning) for x in w)
    assert sol.info["reinitialisations"] == 0 and sol.info["divergences"] == []
