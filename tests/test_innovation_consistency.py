"""Innovation consistency diagnostics: NIS per dof per measurement kind, the suggested sigma scale and the warning,
on synthetic innovations and on a simulated drive whose fix sigmas are stated wrong."""

from __future__ import annotations

import re
import warnings
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.backends import get_backend
from fgnav.config import Config
from fgnav.evaluation import evaluate
from fgnav.evaluation.innovations import ConsistencyWarning, innovation_consistency
from fgnav.evaluation.tables import section_table_markdown
from test_graph_sim import TACTICAL, simulate_drive

N_EPOCHS = 400
#: the mean of N χ²(3)/3 draws has standard error √(2 / 3N) = 0.04: 5 standard errors
ATOL_NIS_PER_DOF = 0.2
#: the fix sigmas are stated this many times too small / too large on the simulated drive
SCALE_WRONG = 3.0


def _innovations(scale: float, n: int = N_EPOCHS, dof: int = 3, kind: str = "gnss_pos", seed: int = 0):
    """Innovations of true sigma 1 reported with sigma 1 / scale (rows per component, nis per epoch)."""
    rng = np.random.default_rng(seed)
    nu = rng.standard_normal((n, dof))
    sig = np.full((n, dof), 1.0 / scale)
    z = nu / sig
    nis = np.sum(z * z, axis=1)
    rows = [(float(t), kind, i, nu[t, i], sig[t, i], z[t, i], True, nis[t]) for t in range(n) for i in range(dof)]
    return pd.DataFrame(rows, columns=[S.T, "kind", "component", "innovation", "sigma", "normalized", "accepted",
                                       "nis"])


def test_consistent_innovations_give_one_per_dof_and_no_message():
    out = innovation_consistency(_innovations(1.0))
    st = out["gnss_pos"]
    assert st["dof"] == 3 and st["n_epochs"] == N_EPOCHS and st["n_rejected"] == 0
    assert st["nis_per_dof"] == pytest.approx(1.0, abs=ATOL_NIS_PER_DOF)
    assert st["rms_normalized"] == pytest.approx(1.0, abs=ATOL_NIS_PER_DOF)
    assert st["verdict"] == "consistent" and out["messages"] == []


def test_sigmas_too_small_are_reported_with_the_scale():
    out = innovation_consistency(_innovations(2.9))
    st = out["gnss_pos"]
    assert st["nis_per_dof"] == pytest.approx(2.9**2, rel=0.15)
    assert st["suggested_sigma_scale"] == pytest.approx(2.9, rel=0.08)
    assert st["verdict"] == "sigmas too small"
    assert len(out["messages"]) == 1
    msg = out["messages"][0]
    assert msg.startswith(f"GNSS position NIS {st['nis_per_dof']:.2f} per dof")
    assert f"the fix sigmas look {st['suggested_sigma_scale']:.2g}× too small" in msg


def test_pessimistic_constraint_is_a_verdict_not_a_message():
    out = innovation_consistency(_innovations(0.3, dof=2, kind="nhc"))
    assert out["nhc"]["verdict"] == "sigmas too large" and out["messages"] == []
    out = innovation_consistency(_innovations(0.3, dof=3, kind="gnss_vel"))
    assert out["gnss_vel"]["verdict"] == "sigmas too large" and "too large" in out["messages"][0]


def test_rejections_are_counted_and_few_epochs_give_no_verdict():
    inn = _innovations(1.0)
    inn.loc[inn[S.T] < 40, "accepted"] = False
    st = innovation_consistency(inn)["gnss_pos"]
    assert st["n_rejected"] == 40 and st["rejected_fraction"] == pytest.approx(0.1)
    few = innovation_consistency(_innovations(5.0, n=5))["gnss_pos"]
    assert few["verdict"] == "too few epochs" and few["suggested_sigma_scale"] is None
    assert innovation_consistency(None) == {}


def test_compare_report_lists_every_backend_and_its_messages():
    from fgnav.compare import _innovation_parts

    blocks = {"ekf": {"innovation_consistency": innovation_consistency(_innovations(2.9))},
              "isam2": {"innovation_consistency": innovation_consistency(_innovations(1.0, seed=1))},
              "gnss": {}}
    parts = _innovation_parts(blocks)
    assert parts[0] == "## Innovation consistency"
    table = parts[2]
    assert re.search(r"\| ekf +\| +gnss_pos \|", table) and re.search(r"\| isam2 +\| +gnss_pos \|", table)
    assert not re.search(r"\| gnss +\|", table)
    assert parts[-1].startswith("- ekf: GNSS position NIS") and "isam2:" not in parts[-1]
    assert _innovation_parts({"gnss": {}}) == []


@pytest.fixture(scope="module")
def drive():
    return simulate_drive(duration_s=300.0, seed=2)


def _run(drive, pos_sigma_scale: float):
    cfg = Config(backend="ekf", imu=TACTICAL)
    cfg = replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, pos_sigma_scale=pos_sigma_scale),
                                      policy=replace(cfg.aiding.policy, gate_probability=0.0)))
    sol = get_backend("ekf")(drive, cfg, False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        metrics = evaluate(sol, drive, cfg.evaluation)
    return metrics, [w for w in caught if issubclass(w.category, ConsistencyWarning)]


def test_sim_drive_with_the_true_sigmas_is_consistent(drive):
    metrics, warned = _run(drive, 1.0)
    st = metrics["innovation_consistency"]["gnss_pos"]
    assert st["verdict"] == "consistent", st
    assert not [w for w in warned if "GNSS position" in str(w.message)]
    assert "## Innovation consistency" in section_table_markdown(metrics)


def test_sim_drive_with_sigmas_too_small_warns_and_suggests_the_scale(drive):
    metrics, warned = _run(drive, 1.0 / SCALE_WRONG)
    st = metrics["innovation_consistency"]["gnss_pos"]
    assert st["verdict"] == "sigmas too small"
    # S = H P Hᵀ + R: the state's share makes √(NIS/dof) a little less than the factor the sigmas are off by
    assert 0.6 * SCALE_WRONG < st["suggested_sigma_scale"] < 1.1 * SCALE_WRONG
    assert any("GNSS position NIS" in str(w.message) and "too small" in str(w.message) for w in warned)
    table = section_table_markdown(metrics)
    assert "sigmas too small" in table and "fix sigmas look" in table


def test_sim_drive_with_sigmas_too_large_says_so(drive):
    metrics, _ = _run(drive, SCALE_WRONG)
    st = metrics["innovation_consistency"]["gnss_pos"]
    assert st["verdict"] == "sigmas too large"
    assert st["suggested_sigma_scale"] < 1.0 / (0.6 * SCALE_WRONG)
