"""``fgnav compare`` on a short simulated drive: every backend runs, every file exists and parses, the tables hold
every row, the raw-GNSS row is evaluated at the antenna with the estimated lever arm over the navigation span, and
a second comparison into the same folder refuses without ``--overwrite``.

The drive: :func:`fgnav.datasets.synthetic.load_sim` (120 s standstill, a figure-8 at 5 m/s, standstill), 260 s,
HG4930-grade IMU at 100 Hz, 1 Hz single-point fixes, one injected 12 s GNSS outage in the figure-8, the antenna
lever arm hidden from the backends (the EKF estimates it).
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import asdict, replace

import numpy as np
import pandas as pd
import pytest

from fgnav import compare as C
from fgnav import schema as S
from fgnav.cli import EXIT_BAD_INPUT, main
from fgnav.config import ConfigError, config_from_dict
from fgnav.datasets import load_dataset
from fgnav.io.solution import read_solution_csv
from fgnav.sim.imu import HG4930
from fgnav.types import Solution

ROWS = ["gnss", "ekf", "ekf-rts", "isam2", "isam2-smoothed", "batch"]
LABELS = ["gnss (raw fixes)", "ekf", "ekf-rts", "isam2", "isam2 (smoothed)", "batch"]
NAV_ROWS = ROWS[1:]
#: the sim's region (Calgary anchor): every exported point must lie within this box [deg]
LAT_BOX_DEG, LON_BOX_DEG = (50.5, 51.5), (-114.6, -113.6)
KML_NS = {"k": "http://www.opengis.net/kml/2.2"}
GPX_NS = {"g": "http://www.topografix.com/GPX/1/1"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RTOL_TIMING = 1e-9


def _config_dict() -> dict:
    imu = asdict(HG4930.to_noise_config())
    imu["rate_hz"] = 100.0
    return {
        "backend": "ekf",
        "dataset": {"name": "compare-sim", "kind": "sim",
                    "options": {"duration_s": 260.0, "imu_grade": "hg4930", "imu_rate_hz": 100.0,
                                "gnss_model": "spp", "seed": 2},
                    "outages": {"start_after_first_fix_s": 139.0, "duration_s": 12.0, "period_s": 1000.0}},
        "imu": imu,
        "aiding": {"gnss": {"estimate_lever_arm": True}},
        "evaluation": {"converged_after_alignment_s": 20.0,
                       "sections": [{"name": "figure8", "t_start_s": 125.0, "t_end_s": 165.0}]},
    }


def _toml(d: dict, prefix: str = "") -> str:
    """A TOML text of ``d`` (scalars, inline dicts, arrays of tables) — enough for :func:`_config_dict`."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict) and k != "options":
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                tables.append((f"[{k}]", item))
        else:
            lines.append(f"{k} = {val(v)}")
    out = "\n".join(lines) + "\n"
    for k, v in tables:
        name = f"{prefix}{k}" if not k.startswith("[") else f"[{prefix}{k[1:-1]}]"
        out += f"\n[{name}]\n" + _toml(v, f"{prefix}{k}.")
    return out


@pytest.fixture(scope="module")
def sim():
    cfg = config_from_dict(_config_dict())
    data = load_dataset(cfg.dataset)
    # hide the antenna lever arm: the raw-GNSS row must use the one the EKF estimates
    return cfg, replace(data, lever_arm_b_m=None)


@pytest.fixture(scope="module")
def result(sim, tmp_path_factory):
    cfg, data = sim
    out = tmp_path_factory.mktemp("cmp") / "report"
    return C.compare(cfg, C.DEFAULT_BACKENDS, out, progress=False, data=data)


def _strict_json(path):
    def no_constant(name):
        raise AssertionError(f"{path}: non-standard JSON constant {name}")

    return json.loads(path.read_text(), parse_constant=no_constant)


def test_every_backend_runs_and_isam2_adds_its_smoothed_row(result):
    assert result.failed == {} and not result.partial
    assert list(result.metrics) == ROWS
    assert result.solutions["isam2-smoothed"].backend == "isam2-smoothed"
    for key in NAV_ROWS:
        assert result.metrics[key]["errors"]["converged"]["n_epochs"] > 0, key
    # the smoothed trajectory is a different estimate from the filtered one at the same keyframes
    a = result.solutions["isam2"].traj
    b = result.solutions["isam2-smoothed"].traj
    assert not np.allclose(a[S.LAT].to_numpy()[: len(b)], b[S.LAT].to_numpy()[: len(a)], rtol=0, atol=1e-9)


def test_every_file_exists_and_parses(result):
    out = result.out_dir
    for key in ROWS:
        traj = read_solution_csv(out / key / "solution.csv")
        assert len(traj) == len(result.solutions[key].traj), key
        m = _strict_json(out / key / "metrics.json")
        assert m["row"] == C.row_label(key) and "errors" in m and "timing" in m
    comp = _strict_json(out / "comparison.json")
    assert [r["key"] for r in comp["rows"]] == ROWS and comp["backends"] == list(C.DEFAULT_BACKENDS)
    assert comp["failed"] == {} and comp["partial"] is False
    for f in comp["files"]:
        assert (out / f).is_file(), f
    pngs = sorted((out / "figures").glob("*.png"))
    assert {"position_error.png", "attitude_error.png", "outage_drift.png", "consistency.png"} <= {p.name for p in pngs}
    for p in pngs:
        assert p.read_bytes()[:8] == PNG_MAGIC, p
        assert p.with_suffix(".pdf").read_bytes()[:5] == b"%PDF-", p
    page = (out / "report.html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert page.count("data:image/png;base64,") == len(pngs)
    assert 'src="figures/' not in page  # self-contained: no figure left as a link


def test_kml_and_gpx_hold_every_trajectory_inside_the_drive_area(result):
    out = result.out_dir
    names = ["truth", *ROWS]
    kml = ET.parse(out / "tracks.kml").getroot()
    marks = kml.findall(".//k:Placemark", KML_NS)
    assert [m.find("k:name", KML_NS).text for m in marks] == names
    for m in marks:
        pts = np.array([[float(x) for x in c.split(",")]
                        for c in m.find(".//k:coordinates", KML_NS).text.split()])
        assert len(pts) > 10
        assert ((pts[:, 1] > LAT_BOX_DEG[0]) & (pts[:, 1] < LAT_BOX_DEG[1])).all()
        assert ((pts[:, 0] > LON_BOX_DEG[0]) & (pts[:, 0] < LON_BOX_DEG[1])).all()
    gpx = ET.parse(out / "tracks.gpx").getroot()
    trks = gpx.findall("g:trk", GPX_NS)
    assert [t.find("g:name", GPX_NS).text for t in trks] == names
    for t in trks:
        pts = t.findall(".//g:trkpt", GPX_NS)
        assert len(pts) > 10 and all(LAT_BOX_DEG[0] < float(p.get("lat")) < LAT_BOX_DEG[1] for p in pts)
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d+Z", pts[0].find("g:time", GPX_NS).text)


def _table_rows(md: str, heading: str) -> list[list[str]]:
    """Cells of the first pipe table after the Markdown heading starting with ``heading``."""
    part = md[md.index(heading):]
    lines = part.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    rows = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    return [r for r in rows[2:]]  # header and separator dropped


def test_report_tables_hold_every_row_with_the_metrics_numbers(result):
    md = (result.out_dir / "report.md").read_text()
    for heading in ("## Accuracy after convergence", "## Accuracy over the whole run", "## Section figure8",
                    "## Consistency after convergence", "## Timing"):
        assert [r[0] for r in _table_rows(md, heading)] == LABELS, heading
    section = {"## Accuracy after convergence": "converged", "## Accuracy over the whole run": "all"}
    for heading, sec in section.items():
        for row, key in zip(_table_rows(md, heading), ROWS):
            h = result.metrics[key]["errors"][sec]["horizontal_m"]
            assert row[1] == f"{h['rms']:.3f}" and row[2] == f"{h['p95']:.3f}", (heading, key)
    # the outage table: one column per navigation row (the raw fixes have no epoch inside an outage)
    header = md[md.index("## GNSS outages"):].split("\n| outage")[1].splitlines()[0]
    assert [c.strip() for c in header.strip("|").split("|")][3:] == LABELS[1:]
    outage_rows = _table_rows(md, "## GNSS outages")
    assert outage_rows[0][0] == "1" and [r[0] for r in outage_rows[1:]] == ["mean", "RMS", "worst"]
    for key, cell in zip(NAV_ROWS, outage_rows[0][3:]):
        assert cell == f"{result.metrics[key]['outages']['per_outage'][0]['max_horizontal_m']:.3f}"
    # a thesis Table 5-4 per row and section
    for key in ROWS:
        assert f"### {result.metrics[key]['backend']} on compare-sim" in md
    assert md.count("| North (m)") == len(ROWS) * 3  # all, converged, figure8 (the sim has no section of its own)


def test_raw_gnss_row_is_at_the_antenna_with_the_estimated_lever_arm_over_the_navigation_span(result):
    g = result.metrics["gnss"]
    ekf = result.solutions["ekf"]
    assert g["reference_point"] == "antenna"
    assert g["lever_arm_source"] == "estimated by ekf"
    np.testing.assert_allclose(g["lever_arm_b_m"], ekf.run_info.installation.lever_arm_b_m, rtol=0, atol=0)
    t_nav0 = float(ekf.traj[S.T].iloc[0])
    assert g["errors"]["all"]["t_start_s"] >= t_nav0
    assert g["sections"]["converged"] == result.metrics["ekf"]["sections"]["converged"]
    # the fixes stop inside the outage, the navigation rows do not
    assert g["outages"]["n_evaluated"] == 0
    assert all(result.metrics[k]["outages"]["n_evaluated"] == 1 for k in NAV_ROWS)


def test_timing_covers_every_row(result):
    dur = result.dataset.duration_s
    for key in ROWS:
        t = result.timing[key]
        if key == "gnss":
            assert t["mode"] == "baseline" and t["x_real_time"] is None
            continue
        assert t["wall_time_s"] > 0
        assert t["x_real_time"] == pytest.approx(dur / t["wall_time_s"], rel=RTOL_TIMING)
    isam2 = result.solutions["isam2"]
    assert result.timing["isam2"]["mode"] == "causal"
    assert result.timing["isam2"]["wall_time_s"] == pytest.approx(isam2.run_info.timing.causal_wall_time_s,
                                                                     rel=RTOL_TIMING)
    assert result.timing["isam2-smoothed"]["wall_time_s"] == pytest.approx(isam2.wall_time_s, rel=RTOL_TIMING)
    lat = result.timing["isam2"]
    assert 0 < lat["latency_p50_ms"] <= lat["latency_p95_ms"] <= lat["latency_max_ms"]
    for key in ("ekf-rts", "isam2-smoothed", "batch"):
        assert result.timing[key]["mode"] == "offline" and "latency_p50_ms" not in result.timing[key]


def test_a_second_compare_into_the_folder_refuses_without_overwrite(result, sim, tmp_path, capsys):
    cfg, data = sim
    out = result.out_dir
    before = (out / "comparison.json").read_bytes()
    with pytest.raises(FileExistsError, match="already holds a comparison.*--overwrite"):
        C.compare(cfg, ("gnss",), out, progress=False, data=data)
    assert (out / "comparison.json").read_bytes() == before
    path = tmp_path / "compare-sim.toml"
    path.write_text(_toml(_config_dict()))
    assert main(["compare", str(path), "--out", str(out), "--quiet"]) == EXIT_BAD_INPUT
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "comparison.json").read_bytes() == before


def _no_figures(cfg):
    return replace(cfg, evaluation=replace(cfg.evaluation, figures=False))


def test_overwrite_replaces_the_comparison(sim, tmp_path):
    cfg, data = sim
    cfg = _no_figures(cfg)
    out = tmp_path / "again"
    C.compare(cfg, ("gnss",), out, progress=False, data=data)
    with pytest.raises(FileExistsError):
        C.compare(cfg, ("gnss",), out, progress=False, data=data)
    res = C.compare(cfg, ("gnss",), out, progress=False, overwrite=True, data=data)
    comp = _strict_json(out / "comparison.json")
    assert [r["key"] for r in comp["rows"]] == ["gnss"]
    # no navigation backend: no lever arm to borrow, the fixes are compared at the IMU point (and say so)
    assert res.metrics["gnss"]["lever_arm_source"].startswith("unknown")


def test_a_failing_backend_is_reported_and_the_others_still_run(sim, tmp_path, monkeypatch):
    cfg, data = sim
    cfg = _no_figures(cfg)
    real = C.get_backend

    def broken(name):
        if name == "batch":
            def run(*args, **kwargs):
                raise RuntimeError("solver exploded")
            return run
        return real(name)

    monkeypatch.setattr(C, "get_backend", broken)
    with pytest.warns(RuntimeWarning, match="batch failed"):
        res = C.compare(cfg, ("gnss", "batch"), tmp_path / "f", progress=False, data=data)
    assert res.failed == {"batch": "RuntimeError: solver exploded"}
    assert list(res.metrics) == ["gnss"]
    comp = _strict_json(tmp_path / "f" / "comparison.json")
    assert comp["failed"] == res.failed
    assert "**batch failed**" in (tmp_path / "f" / "report.md").read_text()


@pytest.mark.parametrize("backends, match", [(("ekf", "kalman"), "unknown: \\['kalman'\\]"),
                                             (("ekf", "ekf"), "distinct"), ((), "distinct")])
def test_bad_backend_lists_are_config_errors(sim, backends, match):
    cfg, data = sim
    with pytest.raises(ConfigError, match=match):
        C.compare(cfg, backends, None, progress=False, data=data)


def _solution(backend: str, n: int, wall_s: float, **info) -> Solution:
    traj = {S.T: np.arange(n, dtype=float), S.LAT: np.zeros(n), S.LON: np.zeros(n), S.H: np.zeros(n)}
    return Solution(backend, pd.DataFrame(traj), wall_time_s=wall_s, info=info)


def test_timing_figures_read_both_latency_keys():
    rng = np.random.default_rng(4)
    lat_s = rng.uniform(1e-4, 5e-3, 500)
    t = C.timing_figures(_solution("ekf", 500, 2.0, epoch_latency_s=lat_s.tolist()), 100.0)
    assert t["mode"] == "causal" and t["x_real_time"] == pytest.approx(50.0)
    assert t["mean_ms_per_epoch"] == pytest.approx(4.0)
    assert t["latency_p50_ms"] == pytest.approx(1e3 * np.percentile(lat_s, 50))
    assert t["latency_p95_ms"] == pytest.approx(1e3 * np.percentile(lat_s, 95))
    assert t["latency_max_ms"] == pytest.approx(1e3 * lat_s.max())
    g = C.timing_figures(_solution("isam2", 10, 3.0, causal_wall_time_s=1.5,
                                   latency_epoch_ms={"p50": 1.0, "p95": 2.0, "max": 9.0}), 30.0)
    assert g["wall_time_s"] == 1.5 and g["x_real_time"] == pytest.approx(20.0)
    assert (g["latency_p50_ms"], g["latency_p95_ms"], g["latency_max_ms"]) == (1.0, 2.0, 9.0)
    # the same record on an offline backend (batch runs the causal pass first) is not a latency
    b = C.timing_figures(_solution("batch", 10, 3.0, causal_wall_time_s=1.5,
                                   latency_epoch_ms={"p50": 1.0, "p95": 2.0, "max": 9.0}), 30.0)
    assert b["mode"] == "offline" and b["wall_time_s"] == 3.0 and b["filter_pass_s"] == 1.5
    assert "latency_p50_ms" not in b
    none = C.timing_figures(_solution("ekf", 10, 1.0), 10.0)
    assert "latency_p50_ms" not in none and math.isclose(none["x_real_time"], 10.0)


def test_html_keeps_table_alignment_and_embeds_images(tmp_path):
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "a.png").write_bytes(PNG_MAGIC + b"rest")
    md = ("# T\n\n| name | value |\n| ---- | ----: |\n| x<y | 1.5 |\n\n- item `code`\n\n"
          "![caption a](figures/a.png)\n")
    page = C.html_page("t", md, tmp_path)
    assert '<td style="text-align:right">1.5</td>' in page and "x&lt;y" in page
    assert "<li>item <code>code</code></li>" in page
    assert "data:image/png;base64,iVBORw0KGgpyZXN0" in page and "<figcaption>caption a</figcaption>" in page
