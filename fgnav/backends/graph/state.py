"""Constants, errors and the records of the graph's causal pass (keyframe states, IMU-rate rows, everything
the pass produces)."""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from ... import schema as S

#: sub-steps shorter than this are skipped [s]
MIN_DT_S = 1e-9
#: weight of the "free" rows of rank-deficient square-root informations (keeps them invertible) [-]
FREE_ROW_WEIGHT = 1e-9
#: position change after which the gravity vector of the preintegration is recomputed [m]
GRAVITY_UPDATE_M = 20.0
#: smallest sigma of scale-factor priors and random walks (a configured 0 ppm means "known") [-]
SF_SIGMA_MIN = 1e-9
#: the causal pass records the solver's factor-slot count every this many keyframes (``info["latency_blocks"]``)
SOLVER_COUNT_KEYFRAMES = 100
#: IMU-rate output: the covariance is propagated at sigma nodes this far apart (and at every keyframe) and the
#: sigmas are interpolated linearly in between [s] (module docstring, *IMU-rate output*). Measured on a 180 s
#: drive (tests/test_graph_output_sigma.py, seed 0): sigmas within 0.13 % of nodes at every IMU row (0.5 s:
#: 2.4 %), at about half the run's CPU time of every-row nodes
SIGMA_NODE_S = 0.1


#: columns of ``Solution.innovations`` (as the EKF's, :mod:`fgnav.backends.ekf`)
INNOVATION_COLUMNS = [S.T, "kind", "component", "innovation", "sigma", "normalized", "accepted", "nis"]


class GraphSolverError(RuntimeError):
    """The factor-graph solver failed; the message names the variable, its time and a likely cause."""


# results of the causal pass


@dataclass
class _State:
    pose: gtsam.Pose3
    vel: np.ndarray
    bias: gtsam.imuBias.ConstantBias
    sf: np.ndarray | None = None          # scale factors [acc, gyro] (6,) [-] when estimated


class _ImuOut:
    """IMU-rate output of the causal pass (``graph.output = "imu"``): the predicted state at every IMU sub-step
    (``at_key`` = row indices of the predictions at keyframe times, which the output replaces by the keyframes)
    and the sigma nodes (keyframe joint marginals and propagated covariances, NavState tangent [rot_b, pos_b,
    vel_b]).

    The rows live in growing arrays (about 130 bytes per row); ``t``, ``R``, ``p``, ``v`` are views of the filled
    part, ``io["t"]`` etc. read them as the former dict of lists did (:mod:`fgnav.replay`).
    """

    def __init__(self) -> None:
        self.n = 0
        self._buf = {"t": np.empty(0), "R": np.empty((0, 3, 3)), "p": np.empty((0, 3)), "v": np.empty((0, 3))}
        self.node_t: list = []
        self.node_R: list = []
        self.node_p: list = []
        self.node_P9: list = []
        self.P_start: np.ndarray | None = None          # (15, 15) joint marginal of the newest keyframe
        self.intervals: list = []                       # (k, params, f_c, w, dts, t_ends) to re-integrate
        self.at_key: list = []
        self.node_every: int = 1                        # a sigma node every this many IMU sub-steps

    def extend(self, t, R, p, v) -> None:
        m = len(t)
        if self.n + m > self._buf["t"].shape[0]:
            cap = max(2 * self._buf["t"].shape[0], self.n + m, 1024)
            for key, arr in self._buf.items():
                grown = np.empty((cap,) + arr.shape[1:])
                grown[:self.n] = arr[:self.n]
                self._buf[key] = grown
        for key, x in zip(("t", "R", "p", "v"), (t, R, p, v)):
            self._buf[key][self.n:self.n + m] = x
        self.n += m

    def __getitem__(self, key: str) -> np.ndarray:
        return self._buf[key][:self.n]

    t = property(lambda self: self["t"])
    R = property(lambda self: self["R"])
    p = property(lambda self: self["p"])
    v = property(lambda self: self["v"])


@dataclass
class _Causal:
    """Everything the causal pass produces."""

    t_key: list = field(default_factory=list)             # time of keyframe k
    filt_R: list = field(default_factory=list)
    filt_p: list = field(default_factory=list)
    filt_v: list = field(default_factory=list)
    filt_bias: list = field(default_factory=list)
    filt_P_pose: list = field(default_factory=list)
    filt_P_vel: list = field(default_factory=list)
    filt_sf: list = field(default_factory=list)            # scale-factor estimates [acc, gyro] when estimated
    latency_s: list = field(default_factory=list)          # solver wall time per keyframe update
    latency_cpu_s: list = field(default_factory=list)      # solver CPU time (all threads) per keyframe update
    epoch_time_s: list = field(default_factory=list)       # wall time per keyframe (factors + solver + output)
    solver_factors: list = field(default_factory=list)     # (t_s, factor slots, live factors) inside the iSAM2
    graph: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)
    departed: gtsam.Values = field(default_factory=gtsam.Values)   # estimates when leaving the window
    imu_out: _ImuOut | None = None
    counts: dict = field(default_factory=dict)
    nhc_meta: list = field(default_factory=list)           # (factor index, k, Δt, σ_lat, σ_vert) per NHC factor
    filt_pose: list = field(default_factory=list)
    solver: object = None
    lever_key: int | None = None
    install_key: int | None = None
    vel_meta: list = field(default_factory=list)           # (factor index, k, z_ant_t, ω_eb_b, model, cov) with a lever
    innov: list = field(default_factory=list)              # pre-update innovations, rows as INNOVATION_COLUMNS
    stopped: bool = False                                  # ended early by fgnav.runctl.stop_requested()


@dataclass
class _SubSteps:
    """The IMU sub-steps of one keyframe interval (body axes, scale-factor corrected): ``f_c`` (m, 3) specific force
    rotation-compensated to the sub-step's mid-point [m/s²], ``w`` (m, 3) angular rate [rad/s], ``dts`` (m,) [s],
    ``t_ends`` (m,) sub-step end times [s]."""

    f_c: np.ndarray
    w: np.ndarray
    dts: np.ndarray
    t_ends: np.ndarray

    def rate_at_end(self) -> np.ndarray:
        """ω_ib^b (3,) [rad/s] at the interval's end: the last sub-step's mean rate (a mid-step value) extrapolated
        linearly through the previous one's, ω(t_m) = ω̄_m + (ω̄_m − ω̄_m−1) Δt_m / (Δt_m + Δt_m−1) — the EKF
        kernel's ``_rate_at_end``; the mean alone lags by Δt/2 in the lever-arm velocity R (ω_eb × l)."""
        w_m = self.w[-1]
        if self.dts.size < 2:
            return w_m.copy()
        return w_m + (w_m - self.w[-2]) * self.dts[-1] / (self.dts[-1] + self.dts[-2])


@dataclass
class _Interval:
    """One keyframe interval (ta, tb] preintegrated from keyframe ``k``'s estimate ``state`` (``nav0``) with the
    bias ``bias_lin`` as seen by the corrected rows; ``params`` / ``pim`` the GTSAM preintegration."""

    k: int
    state: _State
    params: object
    pim: object
    nav0: gtsam.NavState
    bias_lin: gtsam.imuBias.ConstantBias
    steps: _SubSteps
    ta: float
    tb: float


@dataclass
class _NewFactors:
    """The factors, initial values and fixed-lag time stamps of one solver update."""

    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    stamps: dict
