"""The INS error model of the e-frame error-state EKF (thesis "Error-state EKF"): layout, F, G·Q·Gᵀ, Φ and Q_k.

Error state (true minus estimate; attitude as a left e-frame perturbation, R_e_b,true = Exp(δθ) R̂_e_b):

======  =========  =========================================================  ==============
block   columns    meaning                                                    unit
======  =========  =========================================================  ==============
POS     0:3        δr^e                                                       m
VEL     3:6        δv^e                                                       m/s
ATT     6:9        δθ^e (the thesis's misalignment ε up to sign)              rad
BA      9:12       accelerometer bias, first-order Gauss-Markov               m/s²
BG      12:15      gyro bias, first-order Gauss-Markov                        rad/s
SA      15:18      accelerometer scale factor, Gauss-Markov (21, 27 states)   -
SG      18:21      gyro scale factor, Gauss-Markov (21, 27 states)            -
BA0     21:24      accelerometer turn-on bias, random constant (27 states)    m/s²
BG0     24:27      gyro turn-on bias, random constant (27 states)             rad/s
======  =========  =========================================================  ==============

followed by optional calibration blocks (random constants): LEVER (antenna lever arm, body, m), MOUNT (mounting
rotation, vehicle frame, rad), NHCP (NHC point, body, m), and GNSSE (time-correlated GNSS position error, world
frame, m: first-order Gauss-Markov, ``aiding.gnss.correlated_error``; its dynamics do not couple to the INS blocks,
so the backend propagates it exactly, Φ = e^(−Δt/τ) I, Q = (1 − Φ²) Σ, outside F).

Dynamics (thesis, with f̃ = f + b_a + diag(f) s_a + w_a and ω̃ likewise):
    δṙ = δv
    δv̇ = N δr − 2 Ω_ie δv − [f^e ×] δθ − R_e_b (δb_a + diag(f^b) δs_a + δb_a0 + w_a)
    δθ̇ = −Ω_ie δθ − R_e_b (δb_g + diag(ω^b) δs_g + δb_g0 + w_g)
    δḃ = −δb / τ_b + w_b,  δṡ = −δs / τ_s + w_s,  turn-on and calibration blocks constant.
Discretisation (thesis, Grewal & Andrews): Φ = I + F Δt (+ ½ (F Δt)² when several IMU samples share one step),
Q_k = ½ Δt (Φ G Q Gᵀ Φᵀ + G Q Gᵀ). Because the white noises are isotropic, G Q Gᵀ is the constant diagonal
returned by :func:`qc_diagonal` (R_e_b σ² I R_e_bᵀ = σ² I).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from numba import njit

from ..constants import OMEGA_IE_RADPS, WGS84_GM_M3PS2
from .noise import ImuNoiseSI


class Err:
    """Fixed column slices of the core error state (see the module docstring)."""

    POS = slice(0, 3)
    VEL = slice(3, 6)
    ATT = slice(6, 9)
    BA = slice(9, 12)
    BG = slice(12, 15)
    SA = slice(15, 18)
    SG = slice(18, 21)
    BA0 = slice(21, 24)
    BG0 = slice(24, 27)


@dataclass(frozen=True)
class Layout:
    """The error-state layout of one run: the core (15, 21 or 27) plus optional calibration blocks.

    Attributes
    ----------
    n_core : 15, 21 or 27
    lever, mount, nhc_point : slices of the calibration blocks, or None when not estimated
    gnss_err : slice of the time-correlated GNSS position error, or None
    n : total dimension
    """

    n_core: int
    lever: slice | None = None
    mount: slice | None = None
    nhc_point: slice | None = None
    gnss_err: slice | None = None

    @staticmethod
    def build(n_core: int, lever: bool = False, mount: bool = False, nhc_point: bool = False,
              gnss_err: bool = False) -> "Layout":
        if n_core not in (15, 21, 27):
            raise ValueError(f"n_core must be 15, 21 or 27, got {n_core}")
        k = n_core
        out = {}
        for name, on in (("lever", lever), ("mount", mount), ("nhc_point", nhc_point), ("gnss_err", gnss_err)):
            if on:
                out[name] = slice(k, k + 3)
                k += 3
        return Layout(n_core, **out)

    @property
    def n(self) -> int:
        last = [s.stop for s in (self.lever, self.mount, self.nhc_point, self.gnss_err) if s is not None]
        return max([self.n_core] + last)

    def columns(self, block: str) -> list[slice]:
        """State slices a measurement-model Jacobian block (:mod:`fgnav.models.measurements` keys) maps onto."""
        if block == "pos":
            return [Err.POS]
        if block == "vel":
            return [Err.VEL]
        if block == "att":
            return [Err.ATT]
        if block == "bg":
            return [Err.BG] + ([Err.BG0] if self.n_core == 27 else [])
        if block in ("lever", "mount", "nhc_point", "gnss_err"):
            s = getattr(self, block)
            return [] if s is None else [s]
        raise KeyError(f"unknown Jacobian block {block!r}")


def qc_diagonal(layout: Layout, noise: ImuNoiseSI) -> np.ndarray:
    """Diagonal of G Q Gᵀ (continuous-time process noise in error-state coordinates), shape (n,)."""
    q = np.zeros(layout.n)
    q[Err.VEL] = noise.acc_wn_mps2_rthz**2
    q[Err.ATT] = noise.gyro_wn_radps_rthz**2
    q[Err.BA] = noise.acc_bias_q
    q[Err.BG] = noise.gyro_bias_q
    if layout.n_core >= 21:
        q[Err.SA] = noise.acc_sf_q
        q[Err.SG] = noise.gyro_sf_q
    return q


@njit(cache=True)
def fill_F(F, n_core, R, f_e, f_b, w_b, r_e, tau_b, tau_s):
    """Write the continuous-time error dynamics matrix F (n, n) in place (module docstring).

    R : (3, 3) R_e_b; f_e : (3,) specific force in ECEF; f_b, w_b : (3,) corrected specific force and angular rate
    in the body frame; r_e : (3,) position (for the gravity gradient N); tau_b, tau_s : correlation times [s].
    """
    F[:, :] = 0.0
    W = OMEGA_IE_RADPS
    rn2 = r_e[0] ** 2 + r_e[1] ** 2 + r_e[2] ** 2
    rn = math.sqrt(rn2)
    c = -WGS84_GM_M3PS2 / (rn2 * rn)
    for i in range(3):
        F[i, 3 + i] = 1.0
        for j in range(3):
            # N = −GM/r³ (I − 3 u uᵀ) + diag(Ω², Ω², 0)  (gravity gradient incl. centrifugal part)
            F[3 + i, j] = c * ((1.0 if i == j else 0.0) - 3.0 * r_e[i] * r_e[j] / rn2)
    F[3, 0] += W * W
    F[4, 1] += W * W
    # −2 Ω_ie δv and −Ω_ie δθ, Ω_ie = [ω_ie ×], ω_ie = (0, 0, Ω)
    F[3, 4] = 2.0 * W
    F[4, 3] = -2.0 * W
    F[6, 7] = W
    F[7, 6] = -W
    # −[f^e ×]
    F[3, 7] = f_e[2]
    F[3, 8] = -f_e[1]
    F[4, 6] = -f_e[2]
    F[4, 8] = f_e[0]
    F[5, 6] = f_e[1]
    F[5, 7] = -f_e[0]
    for i in range(3):
        for j in range(3):
            F[3 + i, 9 + j] = -R[i, j]
            F[6 + i, 12 + j] = -R[i, j]
            if n_core >= 21:
                F[3 + i, 15 + j] = -R[i, j] * f_b[j]
                F[6 + i, 18 + j] = -R[i, j] * w_b[j]
            if n_core == 27:
                F[3 + i, 21 + j] = -R[i, j]
                F[6 + i, 24 + j] = -R[i, j]
    for i in range(9, 15):
        F[i, i] = -1.0 / tau_b
    if n_core >= 21:
        for i in range(15, 21):
            F[i, i] = -1.0 / tau_s


@njit(cache=True)
def propagate_cov(P, F, qc, dt, second_order, Phi_out, work):
    """P ← Φ P Φᵀ + Q_k with Φ = I + FΔt (+ ½(FΔt)²), Q_k = ½Δt(Φ Qc Φᵀ + Qc); Φ written to Phi_out; ``work``
    (n, n) scratch. Element loops and ``np.dot`` into given arrays, not array expressions: numba compiles those
    for seconds (the products are the same BLAS calls as ``@``)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            Phi_out[i, j] = F[i, j] * dt
    if second_order:
        np.dot(Phi_out, Phi_out, work)
        for i in range(n):
            for j in range(n):
                Phi_out[i, j] += 0.5 * work[i, j]
    for i in range(n):
        Phi_out[i, i] += 1.0
    # Φ (P + ½Δt Qc) Φᵀ + ½Δt Qc
    for i in range(n):
        P[i, i] += 0.5 * dt * qc[i]
    np.dot(Phi_out, P, work)
    np.dot(work, Phi_out.T, P)
    for i in range(n):
        P[i, i] += 0.5 * dt * qc[i]
    for i in range(n):
        for j in range(i + 1, n):
            a = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = a
            P[j, i] = a


def F_matrix(layout: Layout, R_e_b, f_e, f_b, w_b, r_e, tau_b: float, tau_s: float) -> np.ndarray:
    """F (n, n) as a new array (for tests and the RTS smoother)."""
    F = np.zeros((layout.n, layout.n))
    fill_F(F, layout.n_core, np.ascontiguousarray(R_e_b, float), np.asarray(f_e, float), np.asarray(f_b, float),
           np.asarray(w_b, float), np.asarray(r_e, float), float(tau_b), float(tau_s))
    return F
