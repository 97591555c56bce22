"""The time-correlated (first-order Gauss-Markov) GNSS position error shared by the backends
(``aiding.gnss.correlated_error``: ``"off"``, ``"fixed"``, ``"reported"``).

The fixes' error is white plus g, a first-order Gauss-Markov process (world frame w; ECEF for the EKF, the graph's
local tangent frame t), correlation time τ (``correlated_tau_s``). Its exact discretisation over Δt (Groves 2013
eq. 3.59 / 3.60) for a constant steady-state covariance Σ:

    g(t + Δt) = φ g(t) + w,   φ = exp(−Δt/τ),   Cov w = (1 − φ²) Σ.

``"fixed"``
    Σ = diag(σ_h², σ_h², σ_v²) in the local NED axes (``correlated_sigma_h_m`` / ``_v_m``), constant; the fixes'
    reported (floored, scaled) covariance R_k is the white part.
``"reported"``
    the reported covariance R_k (world frame, (3, 3), per fix) is the TOTAL error covariance, split per fix into
    a Gauss-Markov part Σ_k = f R_k and a white part (1 − f) R_k, f = ``correlated_fraction``
    (:func:`split_reported`). Σ_k is per fix, per axis (R_k's own axes: NED sigmas, or the receiver's full
    covariance), so the process has a time-varying steady state, handled by :class:`GmVarianceTrack` — the prior
    (model) variance M of g, a deterministic sequence of the data, independent of any estimate:

    between fixes (Σ held at the last fix's Σ_{k−1}):   M ← φ² M + (1 − φ²) Σ_{k−1},  Q = (1 − φ²) Σ_{k−1}
    at fix k (the new Σ_k):                             Q⁺ = [Σ_k − M]₊,  M ← M + Q⁺

    ([A]₊ the positive-semidefinite part of a symmetric A: its eigen-decomposition with the negative eigenvalues
    set to zero). Hence M_k = Σ_k + [M⁻ − Σ_k]₊ ⪰ Σ_k, where M⁻ = φ² M_{k−1} + (1 − φ²) Σ_{k−1}: a rise of the
    reported sigma (new error sources: a canyon, fewer satellites) is an independent increment that takes effect
    at once (M_k = Σ_k exactly), a drop lets the old, larger error decay with the process's own correlation time
    (M relaxes to Σ_k with time constant τ/2: the bias drawn under the worse sky does not vanish because the
    receiver now reports less). Every Q is PSD, and for a constant Σ it is the exact discretisation above (the
    ``"fixed"`` model with Σ = f R). The driving covariance between two fixes j < k that the graph links directly
    is the sum of the steps, each carried by the later φ's (:meth:`GmVarianceTrack.take`): Q_jk = M_k − φ_jk² M_j.
    The first fix starts the chain at its marginal, g ~ N(0, Σ_1).

Default f = 0.8 (``GnssAidingConfig.correlated_fraction``): single-point pseudorange errors are dominated by slowly
varying terms — ionosphere and troposphere residuals, satellite orbit and clock errors (minutes to hours) and
static-receiver multipath (tens of seconds to minutes) — against a white part of receiver code-tracking noise and
the fast multipath of a moving antenna (Groves 2013 §9.3, range error sources; Misra & Enge 2011 ch. 5, error
budget of the user range); the simulator's receivers (:mod:`fgnav.sim.gnss`) are 0.86 (SPP) and 0.9 (phone).
"""

from __future__ import annotations

import numpy as np

#: ``aiding.gnss.correlated_error`` values
GM_MODES = ("off", "fixed", "reported")


def gm_phi(dt_s: float, tau_s: float) -> float:
    """Transition φ = exp(−Δt/τ) [-] of a first-order Gauss-Markov process over ``dt_s`` [s] with correlation
    time ``tau_s`` [s] (Groves 2013 eq. 3.59)."""
    return float(np.exp(-float(dt_s) / float(tau_s)))


def gm_mode(gnss_cfg) -> str:
    """``"off"``, ``"fixed"`` or ``"reported"`` of ``aiding.gnss`` (the config normalises true/false)."""
    return str(gnss_cfg.correlated_error)


def smoother_gm_mode(gnss_cfg) -> str:
    """The mode a smoother (``ekf-rts``, ``batch``) runs with: ``correlated_error`` when it is not ``"off"``,
    else ``smoother_correlated_error`` (``"same"`` = ``"off"``); ``"off"`` with ``estimate_lever_arm``, which the
    graph cannot combine with a Gauss-Markov error (both smoothers keep one model)."""
    mode = gm_mode(gnss_cfg)
    if mode != "off" or gnss_cfg.estimate_lever_arm:
        return mode
    own = str(gnss_cfg.smoother_correlated_error)
    return "off" if own == "same" else own


def gm_fraction(gnss_cfg) -> float:
    """The Gauss-Markov share f of the reported covariance [-]: ``correlated_fraction`` in mode ``"reported"``,
    else 0 (the reported covariance is all white)."""
    return float(gnss_cfg.correlated_fraction) if gm_mode(gnss_cfg) == "reported" else 0.0


def split_reported(cov_total: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(white (1 − f) R, Gauss-Markov Σ = f R) of a fix's total covariance ``cov_total`` R (3, 3) [m²], any
    frame (the parts are in the same frame)."""
    R = np.asarray(cov_total, float)
    return (1.0 - fraction) * R, fraction * R


def gnss_gm_cov(gnss_cfg, R_w_ned: np.ndarray) -> np.ndarray:
    """Steady-state covariance Σ (3, 3) of the ``"fixed"`` Gauss-Markov GNSS position error in the world frame
    ``w`` [m²].

    ``gnss_cfg``: ``aiding.gnss`` (``correlated_sigma_h_m``, ``correlated_sigma_v_m``); ``R_w_ned`` (3, 3): the
    local NED axes (where Σ is diagonal) -> ``w``. Σ_w = R_w_ned diag(σ_h², σ_h², σ_v²) R_w_nedᵀ. In mode
    ``"reported"`` it is only the placeholder prior before the first fix.
    """
    sig = np.array([gnss_cfg.correlated_sigma_h_m, gnss_cfg.correlated_sigma_h_m, gnss_cfg.correlated_sigma_v_m])
    R_w_ned = np.asarray(R_w_ned, float)
    return (R_w_ned * sig**2) @ R_w_ned.T


def psd_part(A: np.ndarray) -> np.ndarray:
    """[A]₊: the positive-semidefinite part of the symmetric (3, 3) ``A`` (negative eigenvalues set to 0)."""
    A = 0.5 * (np.asarray(A, float) + np.asarray(A, float).T)
    w, V = np.linalg.eigh(A)
    return (V * np.maximum(w, 0.0)) @ V.T


class GmVarianceTrack:
    """The prior variance M (3, 3) [m², world frame] of the Gauss-Markov fix error with a time-varying steady
    state Σ_k (module docstring), and the driving covariance accumulated since the last :meth:`take`.

    Attributes
    ----------
    tau_s : correlation time τ [s]
    M : (3, 3) current prior variance of g, or None before the first fix
    sigma : (3, 3) the steady state Σ held since the last fix (None before the first)
    Q_acc : (3, 3) driving covariance since the last :meth:`take`, carried to now
    """

    def __init__(self, tau_s: float, sigma0: np.ndarray | None = None):
        """``sigma0``: a constant Σ (mode ``"fixed"``: the track starts stationary there and never rises)."""
        self.tau_s = float(tau_s)
        self.M = None if sigma0 is None else np.array(sigma0, float)
        self.sigma = None if sigma0 is None else np.array(sigma0, float)
        self.Q_acc = np.zeros((3, 3))

    @property
    def started(self) -> bool:
        return self.M is not None

    def relax(self, dt_s: float) -> tuple[float, np.ndarray]:
        """Advance ``dt_s`` [s] with Σ held: returns (φ, Q = (1 − φ²) Σ); M ← φ² M + Q. Before the first fix:
        (φ, zeros)."""
        phi = gm_phi(dt_s, self.tau_s)
        if self.M is None:
            return phi, np.zeros((3, 3))
        Q = (1.0 - phi**2) * self.sigma
        self.M = phi**2 * self.M + Q
        self.Q_acc = phi**2 * self.Q_acc + Q
        return phi, Q

    def at_fix(self, sigma_k: np.ndarray) -> np.ndarray:
        """Fix k reports Σ_k (3, 3): returns the increment Q⁺ = [Σ_k − M]₊ (all of Σ_k at the first fix);
        M ← M + Q⁺, Σ held ← Σ_k."""
        sigma_k = np.asarray(sigma_k, float)
        Qp = sigma_k.copy() if self.M is None else psd_part(sigma_k - self.M)
        self.M = Qp if self.M is None else self.M + Qp
        self.Q_acc = self.Q_acc + Qp
        self.sigma = sigma_k.copy()
        return Qp

    def take(self) -> np.ndarray:
        """The driving covariance accumulated since the previous call (Q_jk = M_k − φ_jk² M_j between the two
        calls' fixes), and restart the accumulation."""
        Q, self.Q_acc = self.Q_acc, np.zeros((3, 3))
        return Q


class GnssErrorStep:
    """The Gauss-Markov transition of the correlated fix error between two fixes, as a (linear) model.

    residual r = −(g_k − φ g_{k−1}) at the estimates (z = 0), Jacobians ∂h/∂δg_k = I, ∂h/∂δg_{k−1} = −φ I,
    covariance (1 − φ²) Σ_w (the discretisation of the module docstring; ``Q_w``: an explicit driving covariance,
    e.g. :meth:`GmVarianceTrack.take` in mode ``"reported"``). The EKF propagates the same φ and Q in its state
    transition; the graph makes one linear factor of it.

    Attributes
    ----------
    t_s : time of the later fix [s]
    phi : φ over the interval [-]
    cov_w : (3, 3) steady-state covariance Σ_w in the world frame [m²]
    Q_w : (3, 3) driving covariance of the step [m²]
    """

    kind = "gnss_err"

    def __init__(self, t_s: float, phi: float, cov_w: np.ndarray, Q_w: np.ndarray | None = None):
        self.t_s, self.phi, self.cov_w = float(t_s), float(phi), np.asarray(cov_w, float)
        self.Q_w = (1.0 - self.phi**2) * self.cov_w if Q_w is None else np.asarray(Q_w, float)

    def linearize_pair(self, g_prev_w: np.ndarray, g_w: np.ndarray):
        """(residual (3,), {"gnss_err": I, "gnss_err_prev": −φ I}, covariance (3, 3)) at the two estimates."""
        r = -(np.asarray(g_w, float) - self.phi * np.asarray(g_prev_w, float))
        jac = {"gnss_err": np.eye(3), "gnss_err_prev": -self.phi * np.eye(3)}
        return r, jac, self.Q_w


def consider_gm_var(var_est_m2: np.ndarray, var_fix_m2: np.ndarray, var_gm_m2: np.ndarray, dt_fix_s: float,
                    tau_s: float) -> np.ndarray:
    """The variance [m²] per axis that the fixes' Gauss-Markov error leaves in a position estimate made as if the
    fixes were white (mode ``"off"``): a consider term, added to the estimator's own variance, never estimated.

    ``var_est_m2`` (n, 3): the estimator's position variance; ``var_fix_m2`` (n, 3): the variance of the fixes
    it used (floored, scaled; the latest fix per row); ``var_gm_m2`` (n, 3) or (3,): the variance of the fixes'
    first-order Gauss-Markov error of correlation time τ = ``tau_s`` [s] (:func:`gm_var_bound`); same axes;
    ``dt_fix_s``: the fix interval [s].

    An estimator that treats fixes of variance r² as white and reports s² has averaged N = r² / s² of them
    (an information count); as an exponential average of memory T over fixes Δt apart, s² = r² Δt / (2T), so
    T = N Δt / 2. The same average applied to a Gauss-Markov error of variance g² leaves g² τ / (τ + T) (a
    first-order low-pass of time constant T on a first-order process of correlation time τ: the integral of the
    product of their spectra, Gelb 1974 §3.8; Maybeck 1979 §4.11). Hence

        Δσ² = g² τ / (τ + r² Δt / (2 s²)),

    at most g² (T ≪ τ, e.g. far into an outage, where s² is mostly the INS drift and is kept whole) and about
    2 g² τ s² / (r² Δt) for a long average (T ≫ τ: the white-model variance shrinks with every fix, the
    correlated error does not). The white part's own contribution stays inside s² (conservative by at most the
    share of s² that the Gauss-Markov part of r² accounts for). NaN where a variance is not finite.
    """
    s2 = np.asarray(var_est_m2, float)
    r2 = np.asarray(var_fix_m2, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        memory_s = r2 * float(dt_fix_s) / (2.0 * s2)
        return np.asarray(var_gm_m2, float) * float(tau_s) / (float(tau_s) + memory_s)


def gm_var_bound(var_fix_m2: np.ndarray, var_white_m2: np.ndarray | None, fraction: float) -> np.ndarray:
    """The Gauss-Markov variance g² [m²] per axis assumed for the consider term, from the fixes' variance
    ``var_fix_m2`` r² (n, 3) and the white variance w² the fixes show (``var_white_m2``, (n, 3) or (3,), from
    their fix-to-fix differences against the solution; None or NaN: unknown):

        g² = max(0, min(f r²,  r² − w²,  f / (1 − f) · w²)),   f = ``fraction``.

    The reported variance is taken as the fixes' total error, at most f of it slowly varying (module
    docstring); the white part is observable (differences of consecutive fixes against the INS-carried
    solution), the slow part is not (the solution follows it). So the slow part is what the total leaves beyond
    the white part seen (r² − w²: nothing for fixes as white as they report), and no more than f / (1 − f) times
    that white part: a receiver that reports sigmas several times its actual error would otherwise make the term
    as conservative as its sigmas. With w² unknown: f r².
    """
    r2 = np.asarray(var_fix_m2, float)
    g2 = float(fraction) * r2
    if var_white_m2 is None:
        return g2
    w2 = np.broadcast_to(np.asarray(var_white_m2, float), r2.shape)
    known = np.isfinite(w2)
    bound = np.minimum(r2 - w2, float(fraction) / (1.0 - float(fraction)) * w2)
    return np.where(known, np.maximum(0.0, np.minimum(g2, bound)), g2)

def gm_prior_var_step(M_prev: np.ndarray | None, sigma_prev: np.ndarray | None, sigma_k: np.ndarray, dt_s: float,
                      tau_s: float) -> np.ndarray:
    """The prior variance M_k (3,) [m²] of the Gauss-Markov error after fix k for a diagonal steady state: the
    recursion of :class:`GmVarianceTrack` per axis, M ← φ² M + (1 − φ²) Σ_{k−1} over ``dt_s``, then M ← max(M, Σ_k)
    (for diagonal matrices M + [Σ_k − M]₊ is the element-wise maximum); ``M_prev`` None: the first fix, M = Σ_k.
    NaN marks an unknown steady state: in Σ_k it leaves M's axis at its relaxed value, in Σ_{k−1} M is held, and
    an unknown M (NaN) starts again at Σ_k."""
    sig_k = np.asarray(sigma_k, float)
    if M_prev is None:
        return sig_k.copy()
    M_prev = np.asarray(M_prev, float)
    phi2 = gm_phi(dt_s, tau_s) ** 2
    sig_prev = np.asarray(sigma_prev, float)
    M = phi2 * M_prev + (1.0 - phi2) * np.where(np.isfinite(sig_prev), sig_prev, M_prev)
    return np.fmax(M, sig_k)


def gm_prior_var_diag(t_s: np.ndarray, sigma_m2: np.ndarray, tau_s: float) -> np.ndarray:
    """(m, 3) the prior variance M_k [m²] after each fix at ``t_s`` (m,) [s] of steady states ``sigma_m2`` (m, 3)
    (:func:`gm_prior_var_step` in sequence)."""
    sig = np.asarray(sigma_m2, float)
    t = np.asarray(t_s, float)
    out = np.empty_like(sig)
    M = None
    for k in range(len(t)):
        M = gm_prior_var_step(M, sig[k - 1] if k else None, sig[k], t[k] - t[k - 1] if k else 0.0, tau_s)
        out[k] = M
    return out


__all__ = ["GM_MODES", "gm_phi", "gm_mode", "smoother_gm_mode", "gm_fraction", "split_reported", "gnss_gm_cov", "psd_part",
           "consider_gm_var", "gm_var_bound", "gm_prior_var_diag", "gm_prior_var_step",
           "GmVarianceTrack", "GnssErrorStep"]
