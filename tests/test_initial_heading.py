"""An unknown initial heading found by likelihood over a bank of headings (issue 13,
:mod:`fgnav.backends.initial_heading`): a walker whose fixes give no course starts within the bank's half-spacing of
its true heading, with an honest sigma; a heading the alignment knows is left alone; ``"off"`` keeps it."""

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends import initial_heading as ih
from fgnav.config import replace as cfg_replace
from fgnav.constants import DEG
from fgnav.ins.alignment import align
from fgnav.results import AlignmentSummary
from fgnav.rotations import R_to_euler
from fgnav.sim.scenarios import build, draw_spec, scenario_config

#: seeds searched for a scenario (drawing is cheap, nothing is built)
DRAW_SEEDS = range(1, 201)


def _truth_heading_rad(ds, t_s: float) -> float:
    t = ds.truth[S.T].to_numpy(float)
    psi = np.unwrap(np.radians(ds.truth["heading_deg"].to_numpy(float)))
    return float(np.interp(t_s, t, psi))


def _wrapped(x: float) -> float:
    return float(np.angle(np.exp(1j * x)))


def _first(platform: str, unknown_heading: bool):
    """The first drawn scenario of ``platform`` whose alignment heading is (not) unknown, built, and its config."""
    for s in DRAW_SEEDS:
        spec = draw_spec(s)
        if spec.platform != platform:
            continue
        ds, cfg = build(spec), scenario_config(spec, "ekf")
        if (align(ds, cfg).sigma_att_rad[2] > ih.SEARCH_MIN_SIGMA_DEG * DEG) == unknown_heading:
            return ds, cfg
    raise LookupError(platform)


@pytest.fixture(scope="module")
def walker():
    with pytest.warns(UserWarning):      # the alignment warns that its heading is unknown
        return _first("pedestrian", True)


def test_an_unknown_heading_is_found_within_the_banks_half_spacing(walker):
    ds, cfg = walker
    init = ih.aligned(ds, cfg)
    rec = init.info["heading_search"]
    assert "chosen_deg" in rec and len(rec["loglik"]) == ih.N_HYPOTHESES
    err = _wrapped(float(R_to_euler(init.R_ned_b)[2]) - _truth_heading_rad(ds, init.t_s))
    half = 0.5 * ih.spacing_deg() * DEG
    assert abs(err) <= half
    # honest: the start's sigma covers at least the half-spacing and the error
    assert init.sigma_att_rad[2] >= max(half, abs(err)) - 1e-12
    assert init.info["sigma_heading_deg"] == pytest.approx(init.sigma_att_rad[2] / DEG)
    summary = AlignmentSummary.from_info(init.info)     # what run_info and metrics.json carry
    assert summary.heading_search == rec["reason"] and summary.heading_search_loglik_gain >= ih.MIN_GAIN


def test_off_keeps_the_alignments_heading(walker):
    ds, cfg = walker
    off = cfg_replace(cfg, alignment=cfg_replace(cfg.alignment, heading_search="off"))
    a, b = align(ds, off), ih.aligned(ds, off)
    np.testing.assert_array_equal(a.R_ned_b, b.R_ned_b)
    assert "heading_search" not in b.info


def test_a_known_heading_is_not_searched():
    ds, cfg = _first("highway-car", False)
    a, b = align(ds, cfg), ih.aligned(ds, cfg)
    np.testing.assert_array_equal(a.R_ned_b, b.R_ned_b)
    assert "heading_search" not in b.info
