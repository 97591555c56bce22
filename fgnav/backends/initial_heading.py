"""An initial heading the data could not give, found by likelihood over a bank of headings (issue 13).

Without a GNSS course at the start (a walker's 6-10 m phone fixes, velocity-free fixes at walking speed) the
alignment reports the heading as unknown (σ ≈ 180°). An error-state filter started there linearises about a
heading that may be 90-180° wrong: its covariance collapses onto a wrong heading within seconds (a walker's
heading error −96° at 180° σ became −66° at 2.7° σ in 30 s, and the drive ended 140 m off). The small-angle error
state holds to a few tens of degrees, so the heading is found first.

:func:`aligned` is :func:`fgnav.ins.alignment.align` followed, when ``[alignment] heading_search = "auto"`` and
the heading sigma exceeds :data:`SEARCH_MIN_SIGMA_DEG`, by the search: the causal EKF runs over the first
:data:`WINDOW_S` of fixes after the alignment from :data:`N_HYPOTHESES` headings :data:`spacing` apart, each with
a heading sigma of half the spacing, without the χ² gate (every run scores every fix). The runs are scored by the
Student-t log-likelihood of their GNSS innovations (:func:`fgnav.backends.second_pass.gnss_log_likelihood`), a
Gaussian-sum filter's weights w_k ∝ exp(ln L_k) over equal priors (Alspach & Sorenson 1972). The best heading
gives σ² = (spacing/2)² + Σ w_k Δψ_k², Δψ_k its distance to each hypothesis; its run, smoothed (EKF + RTS)
over the window, gives the start: the smoothed heading at the alignment time, with that σ (the smoother's own
sigma is not used: the run that follows scores the window's fixes again, and on a walker's time-correlated phone
fixes it was 4× over-confident: 8° errors at 1-2° sigma on seeds 2, 7010, 7049, 1033). When the best
hypothesis is not ahead of the median one by :data:`MIN_GAIN` (a window without motion), the alignment stays.
Every backend starts from the same result (the EKF, the graph, ``fgnav replay``); ``info["heading_search"]``
records the hypotheses, their ln L and the decision.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np

from ..config import Config
from ..constants import DEG
from ..rotations import R_to_euler, euler_to_R
from ..types import Dataset, InitialState
from .time_offset import leading_window

#: the heading is searched when the alignment's sigma exceeds this [deg]: beyond it the small-angle error state's
#: linearisation (sin x ≈ x within 5 % to 30°) no longer holds
SEARCH_MIN_SIGMA_DEG = 30.0
#: headings of the bank, spread evenly over the circle (30° apart: each within the small-angle regime of its
#: neighbours' half-spacing)
N_HYPOTHESES = 12
#: span of fixes after the alignment the runs score [s]
WINDOW_S = 120.0
#: least ln L lead of the best hypothesis over the median one to adopt it (e² ≈ 7.4: a clear likelihood ratio)
MIN_GAIN = 2.0


def spacing_deg() -> float:
    """Heading spacing of the bank [deg]."""
    return 360.0 / N_HYPOTHESES


def _with_heading(init: InitialState, heading_rad: float, sigma_rad: float, info: dict) -> InitialState:
    """``init`` turned to ``heading_rad`` (roll and pitch kept), its heading sigma ``sigma_rad``; the static tilt's
    bias map turns with it (A' = R_z(Δψ) A: the levelling combination rotates with the heading)."""
    roll, pitch, heading0 = R_to_euler(init.R_ned_b)
    sig = np.array(init.sigma_att_rad, float)
    sig[2] = sigma_rad
    A = init.att_per_acc_bias
    if A is not None:
        d = heading_rad - float(heading0)
        Rz = np.array([[np.cos(d), -np.sin(d), 0.0], [np.sin(d), np.cos(d), 0.0], [0.0, 0.0, 1.0]])
        A = Rz @ A
    return replace(init, R_ned_b=euler_to_R(float(roll), float(pitch), float(heading_rad)), sigma_att_rad=sig,
                   att_per_acc_bias=A, info={**init.info, **info})


def _window(data: Dataset, cfg: Config, init: InitialState) -> tuple[Dataset, Config]:
    """The first :data:`WINDOW_S` of fixes after the alignment, and the gate-free config the bank runs with."""
    t_fix0 = float(data.gnss["t_s"].iloc[0])
    window = leading_window(data, init.t_s - t_fix0 + WINDOW_S)
    return window, replace(cfg, aiding=replace(cfg.aiding, policy=replace(cfg.aiding.policy, gate_probability=0.0)))


def _scores(window: Dataset, c: Config, init: InitialState, headings_rad: np.ndarray) -> np.ndarray:
    """(K,) ln L of the gate-free EKF from ``init`` turned to each of ``headings_rad`` (K,) over the window."""
    from . import get_backend                          # noqa: PLC0415 (the EKF module imports this package)
    from .second_pass import gnss_log_likelihood       # noqa: PLC0415

    ekf = get_backend("ekf").__wrapped__               # the innovations only: no consider term
    half = 0.5 * spacing_deg() * DEG
    out = np.full(headings_rad.size, -np.inf)
    for k, psi in enumerate(headings_rad):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")           # the bank's own runs report nothing
            try:
                out[k] = gnss_log_likelihood(ekf(window, c, False, _with_heading(init, float(psi), half, {})))
            except (RuntimeError, ValueError, np.linalg.LinAlgError):
                pass
    return out


def search_heading(data: Dataset, cfg: Config, init: InitialState) -> InitialState:
    """``init`` with the heading of the module docstring's search (or unchanged, with the reason recorded)."""
    tic = time.perf_counter()
    heading0 = float(R_to_euler(init.R_ned_b)[2])
    psi = heading0 + np.arange(N_HYPOTHESES) * spacing_deg() * DEG
    window, c = _window(data, cfg, init)
    ll = _scores(window, c, init, psi)
    rec = {"hypotheses_deg": [float(np.degrees(np.angle(np.exp(1j * p)))) for p in psi],
           "loglik": [float(x) for x in ll]}
    finite = np.isfinite(ll)
    best = int(np.argmax(np.where(finite, ll, -np.inf)))
    gain = float(ll[best] - np.median(ll[finite])) if finite.any() else 0.0
    if not finite.any() or gain < MIN_GAIN:
        rec.update(reason=f"ln L lead {gain:.1f} < {MIN_GAIN}: the window does not tell the heading; the "
                          "alignment's heading kept", wall_time_s=time.perf_counter() - tic)
        return replace(init, info={**init.info, "heading_search": rec})
    w = np.where(finite, np.exp(ll - ll[best]), 0.0)
    w /= w.sum()
    d = np.angle(np.exp(1j * (psi - psi[best])))        # wrapped distance to the best [rad]
    half = 0.5 * spacing_deg() * DEG
    sigma_bank = float(np.sqrt(half**2 + w @ d**2))
    heading, sigma = _refined(window, c, init, float(psi[best]), sigma_bank)
    rec.update(bank_deg=rec["hypotheses_deg"][best], bank_sigma_deg=sigma_bank / DEG,
               chosen_deg=float(np.degrees(np.angle(np.exp(1j * heading)))), sigma_deg=sigma / DEG,
               loglik_gain=gain, reason=f"best of {N_HYPOTHESES} headings by {gain:.1f} in ln L over the median, "
                                        "refined by the smoothed start of its run",
               wall_time_s=time.perf_counter() - tic)
    info = {"heading_search": rec, "heading_source": f"likelihood search over {N_HYPOTHESES} headings",
            "sigma_heading_deg": sigma / DEG,
            "roll_pitch_heading_deg": [*init.info.get("roll_pitch_heading_deg", [np.nan, np.nan])[:2],
                                       rec["chosen_deg"]]}
    return _with_heading(init, heading, sigma, info)


def _refined(window: Dataset, c: Config, init: InitialState, heading_rad: float, sigma_rad: float):
    """(heading, sigma) [rad] at the start: the RTS-smoothed heading of the window's run from the bank's best
    ``heading_rad``, with the bank's ``sigma_rad`` (module docstring); the bank's heading when that run fails."""
    from .ekf.estimator import filter_and_smoother     # noqa: PLC0415 (the EKF module imports this one)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            _, smo = filter_and_smoother(window, c, False, _with_heading(init, heading_rad, sigma_rad, {}))
        except (RuntimeError, ValueError, np.linalg.LinAlgError):
            return heading_rad, sigma_rad
    h = float(smo.traj["heading_deg"].iloc[0])
    return (h * DEG, sigma_rad) if np.isfinite(h) else (heading_rad, sigma_rad)


def aligned(data: Dataset, cfg: Config) -> InitialState:
    """:func:`fgnav.ins.alignment.align`, then :func:`search_heading` when the heading is unknown (module
    docstring)."""
    from ..ins.alignment import align                 # noqa: PLC0415

    init = align(data, cfg)
    if cfg.alignment.heading_search == "auto" and init.sigma_att_rad[2] > SEARCH_MIN_SIGMA_DEG * DEG:
        return search_heading(data, cfg, init)
    return init


__all__ = ["aligned", "search_heading", "SEARCH_MIN_SIGMA_DEG", "N_HYPOTHESES", "WINDOW_S"]
