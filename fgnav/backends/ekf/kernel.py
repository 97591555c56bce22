"""The EKF's numba propagation kernel: mechanization of a segment's IMU sub-steps and the covariance step.

Per IMU sub-step of a segment (:class:`fgnav.models.stream.ImuSegment`): bias/scale correction and coning/sculling
of the increments (:func:`fgnav.ins.mechanization.correct_increments`), the e-frame mechanization step
(:func:`fgnav.ins.mechanization.mech_step`); every ``ekf.cov_interval_s`` the covariance step
P ← Φ P Φᵀ + Q_k with F of :func:`fgnav.ins.error_model.fill_F` at the mean specific force of the interval
(:func:`fgnav.ins.error_model.propagate_cov`), and, for the RTS, the segment's transition Φ_seg ← Φ Φ_seg.

The kernel's arguments are grouped (numba takes tuples of arrays at no cost):

- ``nom`` = (r, v, q, bg, ba, sg, sa): ECEF position [m] (3,), velocity [m/s] (3,), q_e_b (4,), total gyro and
  accelerometer biases [rad/s], [m/s²] (3,) and scale factors [-] (3,); r, v, q are updated in place;
- ``seg`` = (dt_s (m,), gyro_radps (m, 3), acc_mps2 (m, 3), rows (m,) int, t_s (m,)): the segment's sub-steps;
- ``mem`` = (prev_dth (3,), prev_dv (3,), w_last (3,), sf_reg (6,), sf_acc (7,)): what the kernel carries from one
  segment to the next (previous increments for coning/sculling, the corrected rate ω_ib^b at the segment's end,
  the scale-factor regressor and its accumulator), updated in place;
- ``par`` (:data:`N_PAR`,) float64: the scalar settings, indexed by the ``PAR_*`` constants below;
- ``out`` = (t (N,), r (N, 3), v (N, 3), q (N, 4), P_blocks (N, 3, 3, 3) float32): with ``par[PAR_STORE]`` the state
  after each sub-step goes to row ``rows[k]`` (``ekf.output = "imu"``).

The error state is indexed through :class:`fgnav.ins.error_model.Err`.

Cache rule: numba's on-disk cache (``cache=True``) of :func:`_propagate` is keyed on THIS file's modification time
and size, not on the functions it compiles in (:mod:`fgnav.ins.mechanization`, :mod:`fgnav.ins.error_model`); a
change to those must come with a change to this file (or a cleared ``__pycache__``), or the EKF keeps running the
old compiled code. Last such change: ``propagate_cov`` takes a scratch array (its products ``np.dot`` into given
arrays) and the scalar functions are ``math.*`` (issue 15, compile time; the same bits).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...constants import OMEGA_IE_RADPS
from ...ins.error_model import Err, fill_F, propagate_cov
from ...ins.mechanization import correct_increments, mech_step, mech_workspace, quat_to_R_nb
from ...util import numba_cached

# indices of the kernel's parameter vector ``par`` (float64; flags are 0.0 / 1.0)
PAR_N_CORE = 0          # core error-state size (15, 21, 27)
PAR_TAU_B_S = 1         # bias correlation time [s]
PAR_TAU_S_S = 2         # scale-factor correlation time [s]
PAR_COV_DT_S = 3        # covariance step interval ekf.cov_interval_s [s]
PAR_CONING = 4          # coning/sculling correction on
PAR_DO_PHI = 5          # accumulate the segment's Φ (RTS)
PAR_STORE = 6           # write the state after each sub-step to ``out``
PAR_SF_MODE = 7         # scale-factor regressor: 0 = the step's own mean, 1 = previous window (_sf_regressor_add)
PAR_SF_WINDOW_S = 8     # regressor window [s]
PAR_SF_KAPPA = 9        # regressor significance threshold [sigmas]
PAR_REST = 10           # rest segment: propagate with the Earth rate (ekf.zaru_hold_attitude)
PAR_SF_NOISE = 11       # 6 values: white-noise densities [acc (3) m/s²/√Hz, gyro (3) rad/s/√Hz]
N_PAR = 17

#: the attitude rows of F and its gyro-error column blocks (zeroed on a rest segment): δb_g, δs_g, δb_g0
_ATT_ROWS = (Err.ATT.start, Err.ATT.stop)
_GYRO_ERR_COLS = ((Err.BG.start, Err.BG.stop), (Err.SG.start, Err.SG.stop), (Err.BG0.start, Err.BG0.stop))
#: first columns of the pos / vel / att blocks written to ``out`` P_blocks
_OUT_BLOCKS = (Err.POS.start, Err.VEL.start, Err.ATT.start)


@njit(cache=True, inline="always")
def _sf_regressor_add(sf_reg, sf_acc, dv, dth, dt, par):
    """Accumulate one sample's corrected increments ``dv``, ``dth`` (3,) [m/s], [rad] into ``sf_acc`` (7,); when
    the window of ``par[PAR_SF_WINDOW_S]`` is complete, ``sf_reg`` (6,) ← its mean [f, ω] with every axis whose mean
    lies within ``par[PAR_SF_KAPPA]`` noise sigmas of zero set to 0 (sigma of a window mean = N / √T, N the
    white-noise densities ``par[PAR_SF_NOISE:PAR_SF_NOISE + 6]`` [acc, gyro] in unit/√Hz) and the accumulator is
    cleared.

    Why (errors in variables): the mechanized rate error is δb + ω δs + w, so the scale-factor column of F must be
    the TRUE rate ω. The measured rate ω + w carries the same noise w that drives the attitude error, and a fit of
    that error on its own noise explains noise by scale factor: the estimate is pulled towards +σ²/(ω² + σ²),
    19-33 % on a phone's x/y gyros (hguide-motox / nagoya-motox seed 1, 21 states, end of drive), whose rates in a car
    are mostly below the per-sample noise (0.05 rad/s); with the previous-window regressor ≤ 2.4 %. A regressor
    from an earlier window is independent of the noise now being integrated; axes without a significant mean
    carry no scale-factor information, only noise, and are zeroed (as the graph's ``sf_regressor_min_snr``).
    """
    for i in range(3):
        sf_acc[i] += dv[i]
        sf_acc[3 + i] += dth[i]
    sf_acc[6] += dt
    if sf_acc[6] >= par[PAR_SF_WINDOW_S]:
        T = sf_acc[6]
        kappa = par[PAR_SF_KAPPA]
        for i in range(6):
            mean = sf_acc[i] / T
            sf_reg[i] = mean if abs(mean) > kappa * par[PAR_SF_NOISE + i] / math.sqrt(T) else 0.0
            sf_acc[i] = 0.0
        sf_acc[6] = 0.0


@njit(cache=True, inline="always")
def _zero_gyro_coupling(F, n_core):
    """Rest segment: the attitude rows of F lose their gyro-error columns (δθ̇ = −Ω_ie δθ, :func:`_propagate`)."""
    for i in range(_ATT_ROWS[0], _ATT_ROWS[1]):
        for blk in _GYRO_ERR_COLS:
            for j in range(blk[0], min(blk[1], n_core)):
                F[i, j] = 0.0


@njit(cache=True, inline="always")
def _store_row(out, j, t, r, v, q, P):
    """Row ``j`` of the ``out`` arrays (module docstring) ← time, state and the pos/vel/att covariance blocks."""
    out_t, out_r, out_v, out_q, out_P = out
    out_t[j] = t
    for i in range(3):
        out_r[j, i] = r[i]
        out_v[j, i] = v[i]
    for i in range(4):
        out_q[j, i] = q[i]
    for b in range(3):
        o = _OUT_BLOCKS[b]
        for i in range(3):
            for l in range(3):
                out_P[j, b, i, l] = P[o + i, o + l]


@njit(cache=True, inline="always")
def _rate_at_end(w_out, dth_last, w_prev, dts):
    """ω_ib^b [rad/s] at the END of a segment into ``w_out`` (3,): the last sub-step's mean rate ω̄_m = Δθ_m / Δt_m
    (a mid-interval value) extrapolated linearly through the previous sub-step's mean ``w_prev``:
    ω(t_m) = ω̄_m + (ω̄_m − ω̄_m−1) Δt_m / (Δt_m + Δt_m−1) (the two means sit Δt_m/2 and Δt_m/2 + Δt_m−1/2 before
    t_m). A one-step segment keeps its mean. The epoch's lever-arm velocity R (ω_eb × l) takes this rate: the mean
    alone lags by Δt/2 (2.5 ms at 200 Hz, 0.5 mm/s for a 1.3 m lever arm at 0.14 rad/s² in a figure-8), which the
    first updates after an alignment map into heading (bench/bench_ekf.py outage-exact, sim-noise-free)."""
    m = dts.size
    for i in range(3):
        w_m = dth_last[i] / dts[m - 1]
        w_out[i] = w_m + (w_m - w_prev[i]) * dts[m - 1] / (dts[m - 1] + dts[m - 2]) if m > 1 else w_m


@njit(cache=True, inline="always")
def _mat_assign(A, B):
    """A[:, :] ← B for (n, n) arrays, element by element (numba compiles the array assignment for seconds)."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            A[i, j] = B[i, j]


@njit(cache=True)
def _propagate(nom, P, qc, par, seg, mem, Phi_seg, out):
    """Mechanize the segment's sub-steps and propagate P (module docstring for the argument groups). In place.

    ``qc`` (n,): diagonal of G Q Gᵀ; ``Phi_seg`` (n, n): multiplied by each step's Φ when ``par[PAR_DO_PHI]``.

    ``par[PAR_REST]`` (``ekf.zaru_hold_attitude`` at a standstill, :meth:`_Filter.rest_segment`): the body rate is the
    known Earth rate, ω_ib^b = R_b_e ω_ie^e (Groves 2013 §15.3.3), instead of the measured gyro rate, so the
    attitude is constant in the e-frame and its error obeys δθ̇ = −Ω_ie δθ (the gyro-error columns of the
    attitude rows of F are zero; the caller passes ``qc`` without gyro white noise on the attitude).

    ``mem`` w_last receives the corrected angular rate ω_ib^b at the end of the segment (:func:`_rate_at_end`).
    Scale-factor regressor (columns SA, SG of F; :func:`_sf_regressor_add`): ``par[PAR_SF_MODE]`` 0 = the
    covariance step's own mean specific force / rate; 1 = ``sf_reg`` (6,) [f (3), ω (3)], the thresholded mean of
    the last completed window, accumulated in ``sf_acc`` (7,) [Σ Δv, Σ Δθ, Σ Δt] across segments.
    """
    r, v, q, bg, ba, sg, sa = nom
    dts, gyro, acc, rows, t_sub = seg
    prev_dth, prev_dv, w_last, sf_reg, sf_acc = mem
    n_core = int(par[PAR_N_CORE])
    tau_b, tau_s, cov_dt = par[PAR_TAU_B_S], par[PAR_TAU_S_S], par[PAR_COV_DT_S]
    coning, do_phi, store = par[PAR_CONING] != 0.0, par[PAR_DO_PHI] != 0.0, par[PAR_STORE] != 0.0
    sf_mode, rest = int(par[PAR_SF_MODE]), par[PAR_REST] != 0.0
    n = P.shape[0]
    R, t4a, t4b, fe, dth, dv = mech_workspace()
    F = np.zeros((n, n))
    Phi = np.empty((n, n))
    work = np.empty((n, n))
    s_fe = np.zeros(3)
    s_dv = np.zeros(3)
    s_dth = np.zeros(3)
    m_fe, m_dv, m_dth = np.empty(3), np.empty(3), np.empty(3)
    acc_dt = 0.0
    n_acc = 0
    m = dts.size
    w_prev = np.zeros(3)
    for k in range(m):
        dt = dts[k]
        correct_increments(gyro[k], acc[k], dt, bg, ba, sg, sa, prev_dth, prev_dv, coning, dth, dv)
        if k == m - 2:
            for i in range(3):
                w_prev[i] = prev_dth[i] / dt
        if rest:
            # Δθ_ib^b = R_e_bᵀ ω_ie^e Δt (ω_ie^e = (0, 0, Ω)): zero rotation relative to the Earth
            quat_to_R_nb(q, R)
            for i in range(3):
                dth[i] = R[2, i] * OMEGA_IE_RADPS * dt
        mech_step(r, v, q, dth, dv, dt, R, t4a, t4b, fe)
        for i in range(3):
            s_fe[i] += fe[i] * dt
            s_dv[i] += prev_dv[i]
            s_dth[i] += prev_dth[i]
        acc_dt += dt
        n_acc += 1
        if acc_dt >= cov_dt or k == m - 1:
            quat_to_R_nb(q, R)
            for i in range(3):      # the interval's means (sf_mode 1: the regressor's, copied)
                m_fe[i] = s_fe[i] / acc_dt
                m_dv[i] = s_dv[i] / acc_dt if sf_mode == 0 else sf_reg[i]
                m_dth[i] = s_dth[i] / acc_dt if sf_mode == 0 else sf_reg[3 + i]
            fill_F(F, n_core, R, m_fe, m_dv, m_dth, r, tau_b, tau_s)
            if rest:
                _zero_gyro_coupling(F, n_core)
            propagate_cov(P, F, qc, acc_dt, n_acc > 1, Phi, work)
            if do_phi:
                np.dot(Phi, Phi_seg, work)
                _mat_assign(Phi_seg, work)
            s_fe[:] = 0.0
            s_dv[:] = 0.0
            s_dth[:] = 0.0
            acc_dt = 0.0
            n_acc = 0
        if sf_mode == 1:
            _sf_regressor_add(sf_reg, sf_acc, prev_dv, prev_dth, dt, par)
        if store:
            _store_row(out, rows[k], t_sub[k], r, v, q, P)
    _rate_at_end(w_last, prev_dth, w_prev, dts)


def kernel_cached() -> bool:
    """True when :func:`_propagate` needs no compiling: compiled in this process already, or its code is in numba's
    on-disk cache (``cache=True``: ``__pycache__`` beside this file, or numba's user-wide cache directory when the
    installed package's folder is not writable; ``NUMBA_CACHE_DIR`` overrides both). A stale cache entry (other
    numba or CPU) still compiles, so this is a hint for the progress display, not a guarantee."""
    return numba_cached(_propagate)
