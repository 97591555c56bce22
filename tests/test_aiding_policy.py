"""The one aiding policy (fgnav.aiding.policy): gate, re-admission after a run of rejections, robust weights,
counter names, divergence reasons."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fgnav.aiding.policy import (DIVERGED_POS_SIGMA_M, MIN_ROBUST_WEIGHT, AidingPolicy, constraint_skip,
                                 counter_key, divergence_reason, robust_weight)
from fgnav.config import AidingPolicyConfig, ConfigError, config_from_dict
from fgnav.config.sensors import ConstraintConfig
from fgnav.models.measurements import NhcMeas, ZaruMeas, ZuptMeas

#: a NIS far outside any gate
FAR_NIS = 1e4
#: the policy's clock in these tests [s]
T0 = 100.0


def _policy(gate_probability=0.9999, readmit_after=10, **kw) -> AidingPolicy:
    return AidingPolicy(AidingPolicyConfig(gate_probability=gate_probability, readmit_after=readmit_after, **kw), T0)


def test_gate_threshold_is_the_chi2_quantile():
    p = _policy(0.99, 10)
    for d in (1, 2, 3):
        q = chi2.ppf(0.99, d)
        assert p.passes(q * (1 - 1e-9), d) and not p.passes(q * (1 + 1e-9), d)


def test_the_tabulated_chi2_quantiles_are_scipys_bit_for_bit():
    from scipy.special import gammaincinv  # noqa: PLC0415

    from fgnav.aiding.policy import _CHI2_KNOWN, chi2_quantile  # noqa: PLC0415

    for (prob, dof), q in _CHI2_KNOWN.items():
        assert q == float(2.0 * gammaincinv(dof / 2.0, prob)) == chi2_quantile(prob, dof)
    assert chi2_quantile(0.99, 3) == float(2.0 * gammaincinv(1.5, 0.99))


def test_no_gate_accepts_everything():
    p = _policy(0.0, 10)
    assert all(p.decide("gnss_pos", FAR_NIS, 3, T0).accepted for _ in range(30))
    assert p.summary()["rejected"] == {}


@pytest.mark.parametrize("n", [1, 5, 10])
def test_gnss_readmitted_after_n_rejections_then_the_run_restarts(n):
    p = _policy(0.9999, n)
    got = [p.decide("gnss_pos", FAR_NIS, 3, T0) for _ in range(2 * (n + 1))]
    assert [g.accepted for g in got] == ([False] * n + [True]) * 2
    assert all(g.readmitted == g.accepted for g in got)
    assert p.counts == {"gnss_pos_rejected": 2 * n, "gnss_pos_readmitted": 2, "gnss_pos_accepted": 2}


def test_an_accepted_measurement_ends_the_run():
    p = _policy(0.9999, 3)
    seq = [FAR_NIS, FAR_NIS, 1.0, FAR_NIS, FAR_NIS, FAR_NIS, FAR_NIS]
    acc = [p.decide("gnss_vel", x, 3, T0).accepted for x in seq]
    assert acc == [False, False, True, False, False, False, True]


def test_constraints_are_never_readmitted():
    p = _policy(0.9999, 2)
    key = counter_key("zupt", "imu_still")
    assert not any(p.decide("zupt", FAR_NIS, 3, T0, key=key).accepted for _ in range(20))
    assert p.counts == {"zupt_imu_still_rejected": 20}


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_weight_only_below_one_outside_the_kernel_width(kernel):
    p = _policy(0.0, 10, robust_kernel=kernel, robust_k=1.345)
    assert p.decide("gnss_pos", 1.0, 3, T0).weight == 1.0 or kernel == "cauchy"
    d = p.decide("gnss_pos", 25.0, 3, T0)
    assert d.accepted and d.weight == pytest.approx(max(robust_weight(kernel, 5.0, 1.345), MIN_ROBUST_WEIGHT))
    assert p.counts["gnss_pos_downweighted"] >= 1
    assert p.decide("nhc", 25.0, 2, T0).weight == 1.0     # constraints: no kernel unless asked


def test_divergence_reasons():
    ok = np.ones(3)
    assert divergence_reason(True, ok, ok, False) is None
    assert "NaN" in divergence_reason(False, ok, ok, False)
    assert "negative" in divergence_reason(True, -ok, ok, False)
    assert "blow-up" in divergence_reason(True, ok * (2 * DIVERGED_POS_SIGMA_M) ** 2, ok, False)
    assert "did not hold" in divergence_reason(True, ok, ok, True)


def test_readmission_is_booked_and_a_second_within_the_window_is_a_lockout():
    p = _policy(0.9999, 1)
    invalid: list = []
    p.decide("gnss_pos", 1.0, 3, T0 + 1.0)                      # passes: the output is good up to here
    for t in (T0 + 2.0, T0 + 3.0):
        if p.decide("gnss_pos", FAR_NIS, 3, t).readmitted:
            p.book_reset(t, invalid)
    assert invalid == [(T0 + 1.0, T0 + 3.0)] and not p.lockout
    for t in (T0 + 4.0, T0 + 5.0):
        if p.decide("gnss_pos", FAR_NIS, 3, t).readmitted:
            p.book_reset(t, invalid)
    assert p.lockout
    p.restart(T0 + 6.0)
    assert not p.lockout and p.t_gnss_ok_s == T0 + 6.0


def test_constraint_kernels_come_from_the_policy_section():
    p = _policy(0.0, 10, robust_kernel_nhc="huber")
    assert p.decide("nhc", 25.0, 2, T0).weight < 1.0
    assert p.decide("zupt", 25.0, 3, T0).weight == 1.0


def test_constraint_skip_rules():
    cc = ConstraintConfig()
    fast = cc.zupt_imu_max_speed_mps + 1.0
    assert constraint_skip(ZuptMeas(T0, 0.01, "imu_still"), fast, False, cc) == "speed_gated"
    assert constraint_skip(ZuptMeas(T0, 0.01, "gnss_speed"), fast, False, cc) is None
    assert constraint_skip(ZaruMeas(T0, np.zeros(3), 1e-4), fast, False, cc) == "speed_gated"
    assert constraint_skip(NhcMeas(T0, 0.1, 0.1), 0.0, True, cc) == "dropped_at_zupt"
    assert constraint_skip(NhcMeas(T0, 0.1, 0.1), 0.0, False, cc) is None


@pytest.mark.parametrize("old,new", [("aiding.gnss.gate_probability", "aiding.policy.gate_probability"),
                                     ("ekf.gate_reset_after", "aiding.policy.readmit_after"),
                                     ("graph.gate_reset_count", "aiding.policy.readmit_after"),
                                     ("graph.robust_kernel_nhc", "aiding.policy.robust_kernel_nhc")])
def test_moved_keys_say_where_they_went(old, new):
    d: dict = {}
    cur = d
    parts = old.split(".")
    for k in parts[:-1]:
        cur = cur.setdefault(k, {})
    cur[parts[-1]] = 1
    with pytest.raises(ConfigError, match=new.replace(".", r"\.")):
        config_from_dict(d)
