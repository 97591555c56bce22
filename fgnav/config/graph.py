"""Section ``[graph]``: the GTSAM factor graph (isam2 and batch backends).

IMU noise, GNSS and constraint settings are shared with the EKF (``[imu]``, ``[aiding.*]``, ``[alignment]``); this
section only holds what is specific to the graph: keyframes, solver, factor formulations and per-type robust kernels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .base import check



@dataclass(frozen=True)
class GraphConfig:
    #: maximum keyframe spacing where GNSS is missing [Hz] (keyframes are inserted where epochs are sparser)
    keyframe_rate_hz: float = 1.0
    #: fixed-lag window of the incremental smoother [s]
    lag_s: float = 10.0
    #: Earth rate and Coriolis in the preintegration (``setOmegaCoriolis``)
    use_earth_rate: bool = True
    #: incremental solver: ``fixed_lag`` (IncrementalFixedLagSmoother, bounded latency) or ``full`` (one iSAM2 over
    #: the whole history: exact incremental smoothing, latency grows with time)
    smoother: Literal["fixed_lag", "full"] = "fixed_lag"
    relinearize_threshold: float = 0.1
    relinearize_skip: int = 10
    #: linear solver of iSAM2 (QR is slower but copes with the badly scaled bias random walks of good IMUs)
    factorization: Literal["qr", "cholesky"] = "qr"
    #: non-holonomic constraint: ``between`` (C++ BetweenFactorPose3 with a rank-2 information on the lateral and
    #: vertical displacement of the NHC point; flat cost) or ``custom`` (Python CustomFactor on velocity, for comparison)
    nhc_factor: Literal["between", "custom"] = "between"
    #: preintegration integration-noise density [m²/s³] (GTSAM's integrationCovariance)
    integration_sigma: float = 1e-4
    #: floor on the height-constraint sigma [m]
    height_sigma_floor_m: float = 0.1
    #: filtered output at keyframes (``keyframe``) or at every IMU sample by integrating from the last keyframe
    output: Literal["keyframe", "imu"] = "keyframe"
    #: per-axis gyro and accelerometer scale factors as graph variables (prior ``imu.gyro_sf_sigma_ppm`` /
    #: ``imu.acc_sf_sigma_ppm``, random walk of density 2σ²/``imu.sf_tau_s``): ``auto`` = when the EKF would
    #: carry them (``ekf.n_states >= 21``: one state-model setting serves both backends), ``on``, ``off``
    scale_factors: Literal["auto", "on", "off"] = "auto"
    #: the rate / specific force that maps the scale factors into an interval's effective bias: the mean over the
    #: ``previous`` keyframe interval (independent of this interval's noise; lags by one interval) or over the
    #: ``interval`` itself (errors in variables: the fit explains noise by scale factor). Measured (bench_phone,
    #: isam2 smoothed heading): hguide-motox 2.82° previous / 3.43° interval, nagoya-motox 1.00° / 0.99°
    sf_regressor: Literal["previous", "interval"] = "previous"
    #: regressor components within this many noise sigmas of the interval mean (N / √Δt) are zeroed (0 = off):
    #: on axes with little motion the mean is mostly noise, and fitting a scale factor to it is biased
    sf_regressor_min_snr: float = 3.0
    #: compute the smoothed trajectory at the end of an isam2 run
    smoothed_output: bool = True
    #: installation estimation (``aiding.constraints.estimate_mounting`` / ``estimate_nhc_point``): solve/refit
    #: alternations of the final smoothing and the batch solve
    installation_iterations: int = 3
    #: final smoothing and batch solver iterations and tolerance
    max_iterations: int = 100
    relative_error_tol: float = 1e-12

    def __post_init__(self):
        check(self.keyframe_rate_hz > 0, "graph.keyframe_rate_hz", "must be > 0")
        check(self.lag_s > 0, "graph.lag_s", "must be > 0")
        check(self.relinearize_threshold > 0, "graph.relinearize_threshold", "must be > 0")
        check(self.relinearize_skip >= 1, "graph.relinearize_skip", "must be >= 1")
        for name in ("integration_sigma", "height_sigma_floor_m",
                     "relative_error_tol"):
            check(getattr(self, name) > 0, f"graph.{name}", f"must be > 0, got {getattr(self, name)!r}")
        check(self.sf_regressor_min_snr >= 0, "graph.sf_regressor_min_snr", "must be >= 0")
        check(self.installation_iterations >= 0, "graph.installation_iterations", "must be >= 0")
        check(self.max_iterations >= 1, "graph.max_iterations", "must be >= 1")
