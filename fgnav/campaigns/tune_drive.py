"""Simulated drives on which the IMU white-noise densities are identifiable from the innovations alone.

The innovation log-likelihood (Mehra 1970, 1972; :func:`fgnav.campaigns.tune.innovation_nll`) sees a density
only through its share of the innovation covariance S = H P⁻ Hᵀ + R. Over a GNSS interval T a white noise of
density q^½ grows the velocity error by q_a^½ √T (VRW) and the position error by q_a^½ √(T³/3); the angle
random walk q_g^½ grows a tilt that shows as g q_g^½ √(T³/3) in velocity and g q_g^½ √(T⁵/20) in position
(Groves 2013 §14.2.2 error growth). If these are far below the fix sigma σ the likelihood is flat in q
(the Fisher information per scalar innovation is ½ (∂ ln S / ∂ ln q)², i.e. ½ f² for a share f of S). A design
therefore needs T with σ_IMU(T) ≳ σ, i.e. T ≈ (3 σ² / q_a)^⅓ for the VRW in position:

- **phone class** (MOTOX matched: 0.6 m/s/√h, 34 deg/√h): T ≈ 2 s for a 2 cm fix. Continuous RTK-class fixes
  (2 / 4 cm, GNSS velocity 1 / 2 cm/s) at 5 Hz: each 0.2 s interval already moves velocity by 4.5 mm/s (VRW)
  and 5 mm/s (ARW through tilt) against 1 cm/s; no outages (a 30 s outage grows a 100 m error, beyond the
  linear regime).
- **tactical / industrial class** (HG4930 matched: 0.03 m/s/√h, 0.04 deg/√h): T ≈ 17 s for a 2 cm fix. 1 Hz RTK
  fixes (1 / 2 cm, 1 / 2 cm/s) with outages of 20, 40 and 60 s, 20 s of fixes between them to re-converge: after a
  60 s outage the VRW alone is 0.13 m vertically (where tilt does not enter) and the ARW 0.7 m horizontally;
  the mixture of lengths separates them (horizontal ARW/VRW ratio grows as T).

On every drive the antenna sits at the IMU (zero lever arm): the EKF predicts the antenna velocity with the
last raw gyro sample, v + R (ω × l), whose white noise (per sample N_g / √Δt) it does not carry in R; with a
phone gyro and the 1.3 m arm of the matched set that is 6 cm/s of unmodelled velocity noise, which the
likelihood absorbs as extra gyro noise (measured on the phone drive with that arm, 240 s, seed 5: the NLL per
innovation falls from 1.70 at the true ARW to 0.22 at twice it, against −2.29 at the truth with zero arm).

Held at the simulator's truth (not tuned; they confound the white noise otherwise): the Gauss-Markov bias
sigmas and correlation time, the turn-on bias sigmas, the GNSS sigmas (reported honestly).
"""

from __future__ import annotations

#: dataset options (``dataset.options`` of a ``sim-matched-<grade>`` set) of the tuning drive per IMU grade
TUNING_DRIVES = {
    "motox": {"duration_s": 600.0, "gnss_rate_hz": 5.0, "gnss_sigma_m": [0.02, 0.04],
              "gnss_vel_sigma_mps": [0.01, 0.02], "lever_arm_b_m": [0.0, 0.0, 0.0]},
    "hg4930": {"duration_s": 3600.0, "gnss_rate_hz": 1.0, "gnss_sigma_m": [0.01, 0.02],
               "gnss_vel_sigma_mps": [0.01, 0.02], "lever_arm_b_m": [0.0, 0.0, 0.0],
               "outages_s": [20.0, 40.0, 60.0], "outage_gap_s": 20.0, "outage_first_s": 200.0},
}


def tuning_drive(grade: str) -> dict:
    """A copy of the tuning drive's dataset options for ``grade`` (a key of :data:`TUNING_DRIVES`)."""
    if grade not in TUNING_DRIVES:
        raise ValueError(f"no tuning drive for grade {grade!r}; choose one of {sorted(TUNING_DRIVES)}")
    return {k: (list(v) if isinstance(v, list) else v) for k, v in TUNING_DRIVES[grade].items()}


def outage_windows(t_start_s: float, t_end_s: float, lengths_s, gap_s: float, first_s: float,
                   margin_s: float = 10.0) -> list[tuple[float, float]]:
    """GNSS outage windows (t0, t1) [s]: the first ``first_s`` after ``t_start_s``, then the ``lengths_s`` in
    turn, each followed by ``gap_s`` of fixes, until ``margin_s`` before ``t_end_s``."""
    lengths = [float(x) for x in lengths_s]
    if not lengths:
        return []
    if min(lengths) <= 0 or gap_s <= 0:
        raise ValueError(f"outage lengths and gap must be > 0 s, got {lengths} and {gap_s}")
    out, t, i = [], t_start_s + first_s, 0
    while t + lengths[i % len(lengths)] <= t_end_s - margin_s:
        length = lengths[i % len(lengths)]
        out.append((t, t + length))
        t += length + gap_s
        i += 1
    return out
