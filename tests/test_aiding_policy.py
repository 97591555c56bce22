"""The one aiding policy (fgnav.aiding.policy): gate, re-admission after a run of rejections, robust weights,
counter names, divergence reasons."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fgnav.aiding.policy import (DIVERGED_POS_SIGMA_M, MIN_ROBUST_WEIGHT, AidingPolicy, counter_key,
                                 divergence_reason, robust_weight)

#: a NIS far outside any gate
FAR_NIS = 1e4


def test_gate_threshold_is_the_chi2_quantile():
    p = AidingPolicy(0.99, 10)
    for d in (1, 2, 3):
        q = chi2.ppf(0.99, d)
        assert p.passes(q * (1 - 1e-9), d) and not p.passes(q * (1 + 1e-9), d)


def test_no_gate_accepts_everything():
    p = AidingPolicy(0.0, 10)
    assert all(p.decide("gnss_pos", FAR_NIS, 3).accepted for _ in range(30))
    assert p.summary()["rejected"] == {}


@pytest.mark.parametrize("n", [1, 5, 10])
def test_gnss_readmitted_after_n_rejections_then_the_run_restarts(n):
    p = AidingPolicy(0.9999, n)
    got = [p.decide("gnss_pos", FAR_NIS, 3) for _ in range(2 * (n + 1))]
    assert [g.accepted for g in got] == ([False] * n + [True]) * 2
    assert all(g.readmitted == g.accepted for g in got)
    assert p.counts == {"gnss_pos_rejected": 2 * n, "gnss_pos_readmitted": 2}


def test_an_accepted_measurement_ends_the_run():
    p = AidingPolicy(0.9999, 3)
    seq = [FAR_NIS, FAR_NIS, 1.0, FAR_NIS, FAR_NIS, FAR_NIS, FAR_NIS]
    acc = [p.decide("gnss_vel", x, 3).accepted for x in seq]
    assert acc == [False, False, True, False, False, False, True]


def test_constraints_are_never_readmitted():
    p = AidingPolicy(0.9999, 2)
    key = counter_key("zupt", "imu_still")
    assert not any(p.decide("zupt", FAR_NIS, 3, key=key).accepted for _ in range(20))
    assert p.counts == {"zupt_imu_still_rejected": 20}


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_weight_only_below_one_outside_the_kernel_width(kernel):
    p = AidingPolicy(0.0, 10, kernel, 1.345)
    assert p.decide("gnss_pos", 1.0, 3).weight == 1.0 or kernel == "cauchy"
    d = p.decide("gnss_pos", 25.0, 3)
    assert d.accepted and d.weight == pytest.approx(max(robust_weight(kernel, 5.0, 1.345), MIN_ROBUST_WEIGHT))
    assert p.counts["gnss_pos_downweighted"] >= 1
    assert p.decide("nhc", 25.0, 2).weight == 1.0     # constraints: no kernel unless asked


def test_divergence_reasons():
    ok = np.ones(3)
    assert divergence_reason(True, ok, ok, False) is None
    assert "NaN" in divergence_reason(False, ok, ok, False)
    assert "negative" in divergence_reason(True, -ok, ok, False)
    assert "blow-up" in divergence_reason(True, ok * (2 * DIVERGED_POS_SIGMA_M) ** 2, ok, False)
    assert "did not hold" in divergence_reason(True, ok, ok, True)
