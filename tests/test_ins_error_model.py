"""The INS error model F against finite differences of the nonlinear mechanization; Φ/Q_k discretisation."""

import numpy as np
import pytest

from fgnav.frames import R_ecef_ned, lla_to_ecef
from fgnav.ins.error_model import Err, F_matrix, Layout, propagate_cov, qc_diagonal
from fgnav.ins.mechanization import mechanize
from fgnav.ins.noise import to_si
from fgnav.config import ImuNoiseConfig
from fgnav.rotations import R_to_quat, euler_to_R, exp_so3, log_so3, quat_to_R

DT_S = 0.01
RTOL_F = 0.02          # 2 % of the largest element of a column block
ATOL_F = 1e-9


def _setup():
    lat, lon, h = 0.7, 0.2, 400.0
    r = lla_to_ecef(lat, lon, h)
    R_e_n = R_ecef_ned(lat, lon)
    v = R_e_n @ np.array([15.0, -8.0, 0.5])
    R_e_b = R_e_n @ euler_to_R(0.05, -0.04, 1.2)
    w_b = np.array([0.05, -0.1, 0.3])                     # corrected rates [rad/s]
    f_b = np.array([1.5, -2.0, -9.6])                     # [m/s²]
    bg = np.array([1e-4, -2e-4, 5e-5])
    ba = np.array([0.01, -0.02, 0.03])
    sg = np.array([1e-3, -5e-4, 2e-3])
    sa = np.array([-1e-3, 2e-3, 5e-4])
    w_raw = w_b * (1 + sg) + bg
    f_raw = f_b * (1 + sa) + ba
    return r, v, R_e_b, w_raw, f_raw, bg, ba, sg, sa, w_b, f_b


def _step(r, v, R, w_raw, f_raw, bg, ba, sg, sa):
    rr, vv, qq = mechanize(r, v, R_to_quat(R), np.array([DT_S]), w_raw[None], f_raw[None], bg, ba, sg, sa,
                           coning=False)
    return rr[0], vv[0], quat_to_R(qq[0])


@pytest.mark.parametrize("n_core", [15, 21, 27])
def test_F_matches_mechanization_finite_differences(n_core):
    r, v, R, w_raw, f_raw, bg, ba, sg, sa, w_b, f_b = _setup()
    layout = Layout.build(n_core)
    r1, v1, R1 = _step(r, v, R, w_raw, f_raw, bg, ba, sg, sa)
    f_e = R @ f_b   # mean specific force over the step in ECEF (rotation over one step is below the tolerance)
    F = F_matrix(layout, R1, f_e, f_b, w_b, r, 3600.0, 3600.0)
    expect = F + 0.5 * F @ F * DT_S                            # (Φ − I)/Δt with the second-order Φ
    eps = {Err.POS.start: 1.0, Err.VEL.start: 0.1, Err.ATT.start: 1e-4, Err.BA.start: 1e-3, Err.BG.start: 1e-5,
           Err.SA.start: 1e-4, Err.SG.start: 1e-4, Err.BA0.start: 1e-3, Err.BG0.start: 1e-5}
    num = np.zeros((9, layout.n))
    for j in range(layout.n):
        e = eps[3 * (j // 3)]
        d = np.zeros(3)
        d[j % 3] = e
        rp, vp, Rp = r.copy(), v.copy(), R.copy()
        bgp, bap, sgp, sap = bg.copy(), ba.copy(), sg.copy(), sa.copy()
        blk = 3 * (j // 3)
        if blk == 0:
            rp += d
        elif blk == 3:
            vp += d
        elif blk == 6:
            Rp = exp_so3(d) @ R
        elif blk in (9, 21):
            bap += d
        elif blk in (12, 24):
            bgp += d
        elif blk == 15:
            sap += d
        elif blk == 18:
            sgp += d
        r2, v2, R2 = _step(rp, vp, Rp, w_raw, f_raw, bgp, bap, sgp, sap)
        x0 = np.zeros(9)
        if blk < 9:
            x0[blk:blk + 3] = d
        x1 = np.concatenate([r2 - r1, v2 - v1, log_so3(R2 @ R1.T)])
        num[:, j] = (x1 - x0) / (e * DT_S)
    # rounding floor of the differenced states: ~4 ulp of an ECEF coordinate (6.4e6 m), of v, of the angle
    floor = {Err.POS.start: 4 * np.spacing(6.4e6), Err.VEL.start: 4 * np.spacing(20.0), Err.ATT.start: 1e-15}
    for rows in (Err.POS, Err.VEL, Err.ATT):
        for c0 in range(0, layout.n, 3):
            a = expect[rows, c0:c0 + 3]
            b = num[rows, c0:c0 + 3]
            scale = max(np.abs(a).max(), np.abs(b).max())
            atol = RTOL_F * scale + floor[rows.start] / (eps[c0] * DT_S) + ATOL_F
            np.testing.assert_allclose(b, a, atol=atol,
                                       err_msg=f"rows {rows}, columns {c0}:{c0 + 3}")


def test_bias_blocks_are_gauss_markov():
    layout = Layout.build(27)
    F = F_matrix(layout, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), np.array([6.4e6, 0, 0]), 100.0, 50.0)
    np.testing.assert_allclose(np.diag(F)[Err.BA], -1 / 100.0)
    np.testing.assert_allclose(np.diag(F)[Err.SG], -1 / 50.0)
    assert np.all(F[Err.BG0] == 0) and np.all(F[Err.BA0] == 0)


def test_discretisation_matches_thesis_formula_and_stays_spd():
    """P_k = Φ P Φᵀ + ½Δt(Φ Qc Φᵀ + Qc) (thesis), symmetric PD after many steps."""
    rng = np.random.default_rng(0)
    layout = Layout.build(21)
    qc = qc_diagonal(layout, to_si(ImuNoiseConfig()))
    r, v, R, w_raw, f_raw, bg, ba, sg, sa, w_b, f_b = _setup()
    F = F_matrix(layout, R, R @ f_b, f_b, w_b, r, 3600.0, 3600.0)
    A = rng.normal(size=(layout.n, layout.n))
    P0 = A @ A.T * 1e-4 + np.eye(layout.n) * 1e-6
    P = P0.copy()
    Phi = np.empty_like(P)
    propagate_cov(P, F, qc, DT_S, False, Phi, np.empty_like(P))
    Phi_ref = np.eye(layout.n) + F * DT_S
    Qc = np.diag(qc)
    ref = Phi_ref @ P0 @ Phi_ref.T + 0.5 * DT_S * (Phi_ref @ Qc @ Phi_ref.T + Qc)
    np.testing.assert_allclose(P, ref, rtol=1e-12, atol=1e-18)
    for _ in range(2000):
        propagate_cov(P, F, qc, DT_S, False, Phi, np.empty_like(P))
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0
