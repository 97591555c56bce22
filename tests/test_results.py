"""Typed Solution metadata (fgnav.results): one converter from the backends' info dicts, one naming for both
backends, the metrics.json ``run`` section and the ``valid`` column of solution.csv."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends import ONLINE_BACKENDS, get_backend
from fgnav.compare import timing_figures
from fgnav.config import Config
from fgnav.evaluation import evaluate, write_metrics_json
from fgnav.io.solution import read_solution_csv, write_solution_csv
from fgnav.results import Counts, Latency, RunInfo
from test_graph_sim import TACTICAL, simulate_drive

#: a GNSS position outlier [m] far outside any gate (σ 1 m): every backend must reject it
OUTLIER_M = 50.0


def test_ekf_counters_map_to_the_common_names():
    info = {"update_counts": {"gnss_pos_accepted": 5, "gnss_pos_rejected": 2, "gnss_pos_reset_after_gate_run": 1,
                              "nhc_accepted": 3, "imu_gap_bridged": 4},
            "rejected_counts": {"gnss_pos": 2}, "downweighted_counts": {"gnss_pos": 1}}
    c = Counts.from_info(info)
    assert c == Counts(updates={"gnss_pos": 5, "nhc": 3}, rejected={"gnss_pos": 2}, downweighted={"gnss_pos": 1},
                       gate_resets={"gnss_pos": 1})


def test_graph_counters_map_to_the_common_names():
    """The graph counts every offered measurement under its kind; gated and ignored ones are not used."""
    info = {"factor_counts": {"gnss_pos": 10, "gnss_pos_gated": 3, "gnss_pos_gate_reset": 1, "nhc": 4,
                              "height": 2, "ignored_height": 2, "zupt": 5, "zupt_rejected_moving": 1,
                              "empty_epochs": 1}}
    c = Counts.from_info(info)
    assert c == Counts(updates={"gnss_pos": 7, "nhc": 4, "height": 0, "zupt": 5}, rejected={"gnss_pos": 3},
                       gate_resets={"gnss_pos": 1})


def test_latency_from_per_epoch_seconds_or_the_graph_summary():
    x = np.linspace(0.001, 0.1, 100)
    lat = Latency.from_info({"epoch_latency_s": x.tolist()})
    assert lat.source == "epoch_latency_s"
    assert lat.p50_ms == pytest.approx(1e3 * np.percentile(x, 50), rel=1e-12)
    assert lat.p95_ms == pytest.approx(1e3 * np.percentile(x, 95), rel=1e-12) and lat.max_ms == pytest.approx(100.0)
    g = Latency.from_info({"latency_epoch_ms": {"p50": 2.0, "p95": 9.0, "max": 20.0}})
    assert (g.p50_ms, g.p95_ms, g.max_ms, g.source) == (2.0, 9.0, 20.0, "latency_epoch_ms")
    assert Latency.from_info({}) is None and Latency.from_info({"latency_epoch_ms": {}}) is None


def test_run_info_types_the_consumed_keys_and_keeps_the_rest_in_extra():
    info = {"partial": True, "partial_output": "filtered", "reinitialisations": 1, "invalid_rows": 7,
            "divergences": [{"t_detected_s": 10.0, "reason": "innovations", "invalid_from_s": 8.0,
                             "t_realigned_s": 12.0}],
            "invalid_intervals_s": [(8.0, 10.0)], "lever_arm_estimated_b_m": [0.1, 0.2, 0.3],
            "causal_wall_time_s": 1.5, "n_keyframes": 42, "alignment": {"heading_source": "config"}}
    r = RunInfo.from_info(info, wall_time_s=2.0)
    assert r.partial and r.partial_output == "filtered" and r.reinitialisations == 1 and r.invalid_rows == 7
    assert r.divergences[0].t_realigned_s == 12.0 and r.invalid_intervals_s == ((8.0, 10.0),)
    assert r.installation.lever_arm_b_m == (0.1, 0.2, 0.3) and "lever_arm" in r.installation.estimated
    assert r.timing.wall_time_s == 2.0 and r.timing.causal_wall_time_s == 1.5 and r.timing.latency is None
    assert r.alignment.heading_source == "config"
    assert r.extra == {"n_keyframes": 42}
    assert "extra" not in r.summary_json()


@pytest.fixture(scope="module")
def outlier_runs():
    """The online backends on one simulated drive with one GNSS position outlier."""
    data = simulate_drive(duration_s=90.0, seed=3)
    k = 60
    data.gnss.loc[k, S.H] += OUTLIER_M
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sols = {b: get_backend(b)(data, Config(backend=b, imu=TACTICAL), False) for b in ONLINE_BACKENDS}
    return data, sols


@pytest.mark.parametrize("backend", ONLINE_BACKENDS)
def test_every_backend_counts_the_fixes_it_was_offered_under_one_name(outlier_runs, backend):
    data, sols = outlier_runs
    sol = sols[backend]
    c = sol.run_info.counts
    offered = int((data.gnss[S.T].to_numpy() > sol.alignment_time_s + 1e-6).sum())
    assert c.rejected.get("gnss_pos", 0) == 1
    assert c.updates["gnss_pos"] + c.rejected["gnss_pos"] == offered


def test_latency_is_reported_where_recorded_and_none_elsewhere(outlier_runs):
    data, sols = outlier_runs
    t_isam2 = timing_figures(sols["isam2"], data.duration_s)
    assert 0 < t_isam2["latency_p50_ms"] <= t_isam2["latency_p95_ms"] <= t_isam2["latency_max_ms"]
    # the EKF records no per-epoch latency yet (the shared driver loop will): no column, never a made-up number
    assert sols["ekf"].run_info.timing.latency is None
    assert "latency_p50_ms" not in timing_figures(sols["ekf"], data.duration_s)


def test_metrics_json_has_the_run_section_and_solution_csv_the_valid_column(outlier_runs, tmp_path):
    data, sols = outlier_runs
    sol = sols["ekf"]
    sol.traj.loc[5:9, "valid"] = False
    path = write_metrics_json(tmp_path / "metrics.json", evaluate(sol, data))
    run = json.loads(path.read_text())["run"]
    assert run["counts"]["rejected"] == {"gnss_pos": 1}
    assert run["timing"]["latency"] is None and run["partial"] is False
    back = read_solution_csv(write_solution_csv(sol, tmp_path / "solution.csv"))
    assert (tmp_path / "solution.csv").read_text().splitlines()[0].split(",")[-1] == S.VALID
    np.testing.assert_array_equal(back[S.VALID].to_numpy(), sol.traj[S.VALID].to_numpy(bool))
    assert back[S.VALID].dtype == bool and (~back[S.VALID]).sum() == 5


def test_a_bad_valid_value_names_the_file_column_and_row(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("t_s,lat_deg,lon_deg,h_m,valid\n0,45,7,100,1\n1,45,7,100,maybe\n", encoding="utf-8")
    with pytest.raises(S.InputError, match=r"s\.csv.*column 'valid'.*row 1.*not 1/0 or true/false"):
        read_solution_csv(p)
