"""Walking speed from the step cycle: step cadence from the IMU, stride length from the GNSS speed (issue 13).

A walker's speed is cadence × stride length (Weinberg 2002, Analog Devices AN-602; Groves 2013 §6.4 "pedestrian
dead reckoning"). The stream (:mod:`fgnav.models.stream`) turns it into a horizontal-speed measurement
(:class:`fgnav.models.measurements.StepSpeedMeas`) inside GNSS outages, so that a walker's outage drifts with
its heading error instead of with the double integral of its accelerometer bias. Everything here is causal: a
value at time t uses IMU samples and fixes up to t only, so a replay sees what a batch run sees.

- :func:`step_times` — the steps: peaks of the band-passed specific-force magnitude (the vertical bounce of every
  step; the magnitude does not depend on how the IMU is held).
- :func:`cadence_at` — the step frequency at query times from the steps of the last :data:`CADENCE_WINDOW_S`;
  NaN when the steps there are too few or irregular (standing, a vehicle, an arm movement).
- :func:`stride_at_fixes` — stride samples at the fixes: the fix's horizontal speed (its velocity, or its
  displacement over :data:`DISPLACEMENT_BASELINE_S` without one) over the cadence there.
- :func:`stride_reference` — the stride of the last :data:`STRIDE_WINDOW_S` of fixes before a time: median and
  spread of the samples.
- :class:`StepSpeed` — the step speed and its sigma at an epoch, from the above.
"""

from __future__ import annotations

import numpy as np

from ..frames import lla_to_ned

#: walking step frequencies: 1.4-2.5 Hz for walking, up to 3 Hz running (Weinberg 2002; Groves 2013 §6.4); the
#: band-pass keeps [0.8, 3.5] Hz of the specific-force magnitude: the bounce, not gravity or vehicle vibration
STEP_BAND_HZ = (0.8, 3.5)
#: a step's peak in the band-passed magnitude: a walker's vertical acceleration peaks at 2-5 m/s² per step; standing
#: sway and hand tremor stay below 0.5 m/s² [m/s²]
STEP_PEAK_MIN_MPS2 = 1.0
#: two steps are at least this far apart (3.3 Hz) [s]
STEP_MIN_INTERVAL_S = 0.3
#: the cadence at t is that of the steps in (t − window, t] [s]; at least CADENCE_MIN_STEPS steps, intervals
#: regular to CADENCE_MAX_CV (a gait, not random jolts), the last step within CADENCE_MAX_SILENCE intervals of t
#: and at least CADENCE_MIN_FADE of the window's median step peak (a fading bounce is a walker slowing to a stop,
#: whose cadence no longer tells its speed)
CADENCE_WINDOW_S = 4.0
CADENCE_MIN_STEPS = 4
CADENCE_MAX_CV = 0.35
CADENCE_MAX_SILENCE = 1.5
CADENCE_MIN_FADE = 0.6
#: stride samples: fixes moving faster than this [m/s]; a fix without velocity gets its speed from its
#: displacement over this baseline (a 3-m fix noise over 1 s reads as 4 m/s, over 10 s as 0.4 m/s) [s]
STRIDE_MIN_SPEED_MPS = 0.3
DISPLACEMENT_BASELINE_S = 10.0
#: the stride reference of a time is the median of the samples of the last STRIDE_WINDOW_S of fixes before it, when
#: there are at least STRIDE_MIN_SAMPLES [s], [-]
STRIDE_WINDOW_S = 60.0
STRIDE_MIN_SAMPLES = 10
#: how much a walker's stride changes over an outage, as a fraction of it: walkers change pace by ±10-20 % at a
#: self-selected speed (and Weinberg's stride model errs by 8 %); the stride reference cannot know that change
STRIDE_CHANGE_REL = 0.1
#: normal-consistent scale of the median absolute deviation; the median's standard error over the mean's
MAD_TO_SIGMA = 1.4826
MEDIAN_EFFICIENCY = 1.2533


def _band_pass(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """``x`` (n,) through a causal 2nd-order Butterworth band-pass :data:`STEP_BAND_HZ`, started at rest at x[0]."""
    from scipy.signal import butter, sosfilt, sosfilt_zi  # noqa: PLC0415 (deferred: only walkers need it)

    sos = butter(2, STEP_BAND_HZ, btype="bandpass", fs=rate_hz, output="sos")
    return sosfilt(sos, x, zi=sosfilt_zi(sos) * x[0])[0]


def step_times(t_s: np.ndarray, acc_mps2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], peaks [m/s²]) of the detected steps: peaks ≥ :data:`STEP_PEAK_MIN_MPS2` of the band-passed
    specific-force magnitude, at least :data:`STEP_MIN_INTERVAL_S` apart. ``t_s`` (n,) [s], ``acc_mps2`` (n, 3)
    body specific force [m/s²]. Empty when the IMU rate cannot resolve the band (below 2.5 × its upper edge)."""
    from scipy.signal import find_peaks  # noqa: PLC0415 (deferred, as in _band_pass)

    t = np.asarray(t_s, float)
    none = (np.zeros(0), np.zeros(0))
    if t.size < 16:
        return none
    rate = 1.0 / float(np.median(np.diff(t)))
    if rate < 2.5 * STEP_BAND_HZ[1]:
        return none
    x = _band_pass(np.linalg.norm(np.asarray(acc_mps2, float), axis=1), rate)
    peaks, _ = find_peaks(x, height=STEP_PEAK_MIN_MPS2, distance=max(int(STEP_MIN_INTERVAL_S * rate), 1))
    peaks = peaks[(peaks > 0) & (peaks < x.size - 1)]
    # the parabola through the peak sample and its neighbours: vertex offset ½ (y₋ − y₊) / (y₋ − 2 y₀ + y₊)
    ym, y0, yp = x[peaks - 1], x[peaks], x[peaks + 1]
    offset = 0.5 * (ym - yp) / np.minimum(ym - 2.0 * y0 + yp, -1e-12)
    return t[peaks] + np.clip(offset, -0.5, 0.5) / rate, y0


def cadence_at(steps: tuple[np.ndarray, np.ndarray], t_query_s: np.ndarray) -> np.ndarray:
    """(m,) step frequency [Hz] at ``t_query_s`` (m,): the steps (:func:`step_times`) in
    (t − :data:`CADENCE_WINDOW_S`, t] per second of their span; NaN without a walking gait there (too few steps,
    irregular intervals, a silence since the last step, a fading bounce)."""
    t_steps, peaks = steps
    tq = np.asarray(t_query_s, float)
    out = np.full(tq.size, np.nan)
    hi = np.searchsorted(t_steps, tq, side="right")
    lo = np.searchsorted(t_steps, tq - CADENCE_WINDOW_S, side="right")
    for i in np.flatnonzero(hi - lo >= CADENCE_MIN_STEPS):
        s, p = t_steps[lo[i]:hi[i]], peaks[lo[i]:hi[i]]
        d = np.diff(s)
        med = float(np.median(d))
        if (float(np.std(d)) <= CADENCE_MAX_CV * med and tq[i] - s[-1] <= CADENCE_MAX_SILENCE * med
                and p[-1] >= CADENCE_MIN_FADE * float(np.median(p))):
            out[i] = d.size / (s[-1] - s[0])
    return out


def fix_speeds_mps(t_s: np.ndarray, lat_rad: np.ndarray, lon_rad: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """(n,) horizontal speed of each fix [m/s]: the reported one where finite, else the displacement from the fix
    :data:`DISPLACEMENT_BASELINE_S` earlier (or the nearest one before that) over its time; NaN for the first
    fixes of the record."""
    t = np.asarray(t_s, float)
    v = np.array(speed_mps, float)
    missing = ~np.isfinite(v)
    if missing.any() and t.size > 1:
        lat, lon = np.asarray(lat_rad, float), np.asarray(lon_rad, float)
        en = lla_to_ned(lat, lon, np.zeros(lat.size), (lat[0], lon[0], 0.0))[:, :2]
        j = np.searchsorted(t, t - DISPLACEMENT_BASELINE_S, side="right") - 1
        ok = missing & (j >= 0)
        jj = j[ok]
        v[ok] = np.linalg.norm(en[ok] - en[jj], axis=1) / (t[ok] - t[jj])
    return v


def stride_at_fixes(t_fix_s: np.ndarray, fix_speed_mps: np.ndarray, steps: tuple) -> np.ndarray:
    """(n,) stride samples [m] at the fixes: speed / cadence where the walker walks faster than
    :data:`STRIDE_MIN_SPEED_MPS` with a gait; NaN elsewhere."""
    cad = cadence_at(steps, t_fix_s)
    v = np.asarray(fix_speed_mps, float)
    ok = np.isfinite(cad) & np.isfinite(v) & (v > STRIDE_MIN_SPEED_MPS)
    return np.where(ok, v / np.where(ok, cad, 1.0), np.nan)


def stride_reference(t_fix_s: np.ndarray, stride_m: np.ndarray, t_s: float) -> tuple[float, float] | None:
    """(stride [m], sigma [m]) from the samples ``stride_m`` (n,) of the fixes at ``t_fix_s`` (n,) in the last
    :data:`STRIDE_WINDOW_S` before the last fix at or before ``t_s``: the median, and the root sum of squares of
    its standard error (1.2533 × MAD-sigma / √n) and the stride's change :data:`STRIDE_CHANGE_REL`; None with
    fewer than :data:`STRIDE_MIN_SAMPLES`."""
    j = int(np.searchsorted(t_fix_s, t_s, side="right"))
    if j == 0:
        return None
    i = int(np.searchsorted(t_fix_s, t_fix_s[j - 1] - STRIDE_WINDOW_S, side="left"))
    s = stride_m[i:j]
    s = s[np.isfinite(s)]
    if s.size < STRIDE_MIN_SAMPLES:
        return None
    med = float(np.median(s))
    std_err = MEDIAN_EFFICIENCY * MAD_TO_SIGMA * float(np.median(np.abs(s - med))) / np.sqrt(s.size)
    return med, float(np.hypot(std_err, STRIDE_CHANGE_REL * med))


class StepSpeed:
    """The step speed of a drive: its steps (from the IMU) and stride samples (at its fixes), queried per epoch.

    ``t_imu_s`` (n,) [s], ``acc_mps2`` (n, 3) body specific force [m/s²]; the fixes' ``t_fix_s``, ``lat_rad``,
    ``lon_rad`` and horizontal ``speed_mps`` (m,) (NaN where unreported); ``sigma_cycle_mps`` the within-step speed
    fluctuation [m/s] (``aiding.steps.sigma_cycle_mps``).
    """

    def __init__(self, t_imu_s, acc_mps2, t_fix_s, lat_rad, lon_rad, speed_mps, sigma_cycle_mps: float):
        self.steps = step_times(t_imu_s, acc_mps2)
        self.t_fix_s = np.asarray(t_fix_s, float)
        v = fix_speeds_mps(self.t_fix_s, lat_rad, lon_rad, speed_mps)
        self.stride_m = stride_at_fixes(self.t_fix_s, v, self.steps)
        self.sigma_cycle_mps = float(sigma_cycle_mps)

    def at(self, t_s: float, n_in_outage: int) -> tuple[float, float] | None:
        """(speed [m/s], sigma [m/s]) at ``t_s`` for the ``n_in_outage``-th step update (1, 2, ...) since the last
        fix; None without a gait or a stride reference. Variance σ_c² + n (f σ_L)²: the stride error f σ_L is one
        constant shared by the n updates of an outage, so n of them together weigh what one would."""
        cad = float(cadence_at(self.steps, np.array([t_s]))[0])
        if not np.isfinite(cad):
            return None
        ref = stride_reference(self.t_fix_s, self.stride_m, t_s)
        if ref is None:
            return None
        stride, sigma_stride = ref
        return cad * stride, float(np.sqrt(self.sigma_cycle_mps**2 + n_in_outage * (cad * sigma_stride) ** 2))


__all__ = ["StepSpeed", "step_times", "cadence_at", "fix_speeds_mps", "stride_at_fixes", "stride_reference"]
