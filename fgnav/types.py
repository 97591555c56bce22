"""The two containers every module shares: :class:`Dataset` (inputs) and :class:`Solution` (one result type
for every backend)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from . import schema as S
from .results import RunInfo


@dataclass
class Dataset:
    """Loaded, validated inputs of one drive.

    Attributes
    ----------
    name : dataset name (the config name, e.g. ``hguide-hill``)
    imu : IMU DataFrame (:data:`fgnav.schema.IMU_REQUIRED`), body frame FRD
    gnss : GNSS-fix DataFrame (:data:`fgnav.schema.GNSS_REQUIRED`), antenna positions
    truth : reference trajectory DataFrame or None
    lever_arm_b_m : (3,) GNSS antenna position relative to the IMU, body frame FRD [m]; None if unknown
    truth_lever_arm_b_m : (3,) point the truth refers to, relative to the IMU, body FRD [m]
    R_v_b : (3, 3) IMU-to-vehicle mounting rotation (None: identity / unknown)
    outages : list of (t_start_s, t_end_s) GNSS outages (injected or real), seconds on the data clock
    sections : dict name -> (t_start_s, t_end_s) evaluation sections
    t_display0_s : time shown as zero in tables and figures (e.g. the device's system-time zero)
    meta : provenance and facts (source, licence, rates, truth source, sensor grade)
    odometer : optional wheel-speed DataFrame (``t_s``, ``speed_mps``: signed forward speed of the odometer point,
        the rear axle = ``aiding.constraints.nhc_point_b_m``) [s], [m/s]; None when the drive has none
    """

    name: str
    imu: pd.DataFrame
    gnss: pd.DataFrame
    truth: pd.DataFrame | None = None
    lever_arm_b_m: np.ndarray | None = None
    truth_lever_arm_b_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R_v_b: np.ndarray | None = None
    outages: list[tuple[float, float]] = field(default_factory=list)
    sections: dict[str, tuple[float, float]] = field(default_factory=dict)
    t_display0_s: float = 0.0
    meta: dict = field(default_factory=dict)
    odometer: pd.DataFrame | None = None

    @property
    def imu_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.imu[S.T].to_numpy())))

    @property
    def gnss_rate_hz(self) -> float:
        t = self.gnss[S.T].to_numpy()
        return float(1.0 / np.median(np.diff(t))) if t.size > 1 else 0.0

    @property
    def duration_s(self) -> float:
        t = self.imu[S.T].to_numpy()
        return float(t[-1] - t[0])

    def gnss_available(self) -> pd.DataFrame:
        """GNSS fixes outside the dataset's outages (what a backend may use)."""
        if not self.outages:
            return self.gnss
        t = self.gnss[S.T].to_numpy()
        keep = np.ones(t.size, bool)
        for t0, t1 in self.outages:
            keep &= ~((t >= t0) & (t < t1))
        return self.gnss.loc[keep].reset_index(drop=True)


@dataclass
class Solution:
    """What every backend returns.

    Attributes
    ----------
    backend : backend name (``gnss``, ``ekf``, ``ekf-rts``, ``isam2``, ``batch``)
    traj : DataFrame with :data:`fgnav.schema.SOLUTION_COLUMNS` (IMU point; sigmas NaN where unknown)
    alignment_time_s : time from which the backend's solution is navigation-grade (``converged`` starts 60 s later)
    innovations : optional DataFrame of measurement innovations (t_s, kind, component columns, normalised values)
    wall_time_s : processing wall time [s]
    info : counts and automatic choices as the backend wrote them (untyped; read :attr:`run_info` instead)
    smoothed : for incremental backends, the smoothed trajectory obtained at the end of the run
    """

    backend: str
    traj: pd.DataFrame
    alignment_time_s: float = float("nan")
    innovations: pd.DataFrame | None = None
    wall_time_s: float = float("nan")
    info: dict = field(default_factory=dict)
    smoothed: "Solution | None" = None

    def __post_init__(self) -> None:
        missing = [c for c in S.SOLUTION_COLUMNS if c not in self.traj.columns]
        for c in missing:
            self.traj[c] = np.nan
        self.traj = self.traj[S.SOLUTION_COLUMNS + [c for c in self.traj.columns if c not in S.SOLUTION_COLUMNS]]

    @property
    def run_info(self) -> RunInfo:
        """The typed metadata (:class:`fgnav.results.RunInfo`) of :attr:`info` and :attr:`wall_time_s`, converted
        on access (a backend may complete ``info`` after building the Solution)."""
        return RunInfo.from_info(self.info, self.wall_time_s)


@dataclass
class InitialState:
    """Result of the initial alignment, shared by every backend (ekf and graph start from the same state).

    Attributes
    ----------
    t_s : time of the state (an IMU sample time)
    lat_rad, lon_rad, h_m : IMU position
    vel_ned_mps : (3,) IMU velocity, NED [m/s]
    R_ned_b : (3, 3) attitude
    gyro_bias_radps, acc_bias_mps2 : (3,) bias estimates, body frame [rad/s], [m/s^2]
    sigma_pos_ned_m, sigma_vel_ned_mps, sigma_att_rad : (3,) initial standard deviations
        (attitude: roll/pitch/heading-like small angles about N, E, D)
    sigma_gyro_bias_radps, sigma_acc_bias_mps2 : (3,) initial bias standard deviations
    info : every automatic choice made (static period used, heading source, speed, ...)
    att_per_acc_bias : (3, 3) or None — A [rad per m/s²]: the initial attitude error (NED small angles) is
        A δb_a + ν for an accelerometer-bias error δb_a (body), because a static tilt absorbed the horizontal
        bias (see :meth:`att_acc_bias_cov`); None: attitude and bias errors are independent
    """

    t_s: float
    lat_rad: float
    lon_rad: float
    h_m: float
    vel_ned_mps: np.ndarray
    R_ned_b: np.ndarray
    gyro_bias_radps: np.ndarray
    acc_bias_mps2: np.ndarray
    sigma_pos_ned_m: np.ndarray
    sigma_vel_ned_mps: np.ndarray
    sigma_att_rad: np.ndarray
    sigma_gyro_bias_radps: np.ndarray
    sigma_acc_bias_mps2: np.ndarray
    info: dict = field(default_factory=dict)
    att_per_acc_bias: np.ndarray | None = None

    def att_acc_bias_cov(self, cov_ba_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint initial prior of attitude and accelerometer bias for a bias prior ``cov_ba_b`` (3, 3) [(m/s²)²]:
        (P_att (3, 3) NED [rad²], C_att_ba (3, 3) [rad·m/s²]).

        With δθ = A δb_a + ν (``att_per_acc_bias``): C = A Σ_b, P_att = A Σ_b Aᵀ + diag(σ_att² − diag(A Σ_b Aᵀ))₊,
        whose diagonal is the reported σ_att² wherever that exceeds the bias part (the noise-of-the-mean ν and the
        heading keep their own variance). Without A: diag(σ_att²) and zeros.
        """
        P = np.diag(np.asarray(self.sigma_att_rad, float) ** 2)
        if self.att_per_acc_bias is None:
            return P, np.zeros((3, 3))
        A = np.asarray(self.att_per_acc_bias, float)
        C = A @ np.asarray(cov_ba_b, float)
        ABA = C @ A.T
        return ABA + np.diag(np.maximum(np.diag(P) - np.diag(ABA), 0.0)), C
