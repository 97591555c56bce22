"""IMU synthesis: exact increments from a continuous trajectory, an error model, and grade presets.

Perfect IMU
    Row ``k`` of an IMU stream holds the mean angular rate and mean specific force over ``(t[k-1], t[k]]``
    (the package convention), i.e. ``Δθ_k / Δt_k`` with ``Δθ_k = ∫ ω_ib^b dt`` and ``Δv_k = ∫ f_ib^b dt``,
    integrals of the body-frame quantities (what a strapdown IMU accumulates). They are evaluated by
    Gauss-Legendre quadrature on the trajectory's splines (:meth:`Trajectory.kinematics`), exact to
    numerical precision for the smooth synthetic trajectories.
Error model (Groves 2013 eqs. 4.16-4.17, per axis unless stated)
    ``ω̃ = b_g + (I + M_g) ω + w_g``,  ``f̃ = b_a + (I + M_a) f + w_a`` with
    - ``M``: scale factors on the diagonal (random constants), misalignment / cross-coupling off the diagonal;
    - ``b = b_turn-on + b_GM(t)``: a random constant (turn-on bias) plus a first-order Gauss-Markov bias
      ``b_k = e^{−Δt/τ} b_{k−1} + σ √(1 − e^{−2Δt/τ}) n_k`` started in its steady state (thesis: δḃ = −β δb + w);
    - ``w``: white noise of density N (ARW, VRW): per-row sigma ``N / √Δt`` for a mean rate over Δt;
    - quantization: of the increments with the residual carried to the next sample (accumulator LSB), or of the
      rates (output register LSB, phones);
    - phones: sampling-time jitter (the true intervals vary), time-stamp noise (the stamps differ from the true
      sampling instants) and dropped samples.

Presets (:data:`GRADES`) carry their sources in their ``source`` text; :meth:`ImuErrorModel.to_noise_config` turns
one into the :class:`fgnav.config.ImuNoiseConfig` a benchmark set's filter uses (datasheet units).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from .. import schema as S
from ..config import ImuNoiseConfig
from ..constants import DEG, STANDARD_GRAVITY_MPS2
from .trajectory import Trajectory

DEG_PER_H = DEG / 3600.0
MG = 1e-3 * STANDARD_GRAVITY_MPS2
#: Gauss-Legendre nodes per IMU interval (exact for polynomials of degree 7)
N_QUADRATURE = 4
_CHUNK = 200_000


def _vec3(x) -> np.ndarray:
    a = np.asarray(x, float)
    return np.broadcast_to(a, (3,)).copy()


@dataclass(frozen=True)
class ImuErrorModel:
    """An IMU error model in SI units (see the module docstring for the equations).

    Per-axis parameters may be scalars or 3-tuples (body axes forward, right, down).

    rate_hz : nominal output rate [Hz]
    gyro_wn_radps_rthz, acc_wn_mps2_rthz : white-noise densities [rad/s/√Hz], [m/s²/√Hz]
    gyro_bias_instability_radps, acc_bias_instability_mps2 : Gauss-Markov steady-state sigmas
    bias_tau_s : Gauss-Markov correlation time [s]
    gyro_turn_on_mean_radps, acc_turn_on_mean_mps2 : fixed part of the turn-on bias
    gyro_turn_on_sigma_radps, acc_turn_on_sigma_mps2 : sigma of the random turn-on bias (drawn per seed)
    gyro_sf_sigma, acc_sf_sigma : sigma of the random scale factors [-]
    gyro_misalign_sigma_rad, acc_misalign_sigma_rad : sigma of each off-diagonal element of M [rad]
    gyro_quant_rad, acc_quant_mps : increment LSB (0 = none)
    gyro_lsb_radps, acc_lsb_mps2 : rate-register LSB (0 = none)
    dt_jitter_s : sigma of the true sampling-instant jitter [s]
    stamp_noise_s : sigma of the time-stamp error [s]
    drop_probability : probability that a sample is lost
    source : where the numbers come from
    """

    name: str
    rate_hz: float
    gyro_wn_radps_rthz: float = 0.0
    acc_wn_mps2_rthz: float = 0.0
    gyro_bias_instability_radps: float = 0.0
    acc_bias_instability_mps2: float = 0.0
    bias_tau_s: float = 3600.0
    gyro_turn_on_mean_radps: tuple = (0.0, 0.0, 0.0)
    acc_turn_on_mean_mps2: tuple = (0.0, 0.0, 0.0)
    gyro_turn_on_sigma_radps: float | tuple = 0.0
    acc_turn_on_sigma_mps2: float | tuple = 0.0
    gyro_sf_sigma: float | tuple = 0.0
    acc_sf_sigma: float | tuple = 0.0
    gyro_misalign_sigma_rad: float = 0.0
    acc_misalign_sigma_rad: float = 0.0
    gyro_quant_rad: float = 0.0
    acc_quant_mps: float = 0.0
    gyro_lsb_radps: float = 0.0
    acc_lsb_mps2: float = 0.0
    dt_jitter_s: float = 0.0
    stamp_noise_s: float = 0.0
    drop_probability: float = 0.0
    source: str = ""

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ValueError(f"IMU rate must be > 0 Hz, got {self.rate_hz!r}")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ValueError(f"drop_probability must be in [0, 1), got {self.drop_probability!r}")
        if self.dt_jitter_s < 0 or self.stamp_noise_s < 0 or self.bias_tau_s <= 0:
            raise ValueError("dt_jitter_s and stamp_noise_s must be >= 0 and bias_tau_s > 0")

    def replace(self, **changes) -> "ImuErrorModel":
        return replace(self, **changes)

    def to_noise_config(self, **overrides) -> ImuNoiseConfig:
        """The filter-side model of this grade in datasheet units (:class:`fgnav.config.ImuNoiseConfig`).

        Turn-on sigmas are the largest per-axis RMS of mean and random part (√(mean² + σ²)); scale-factor sigmas
        likewise. Zero parameters (the perfect IMU) are replaced by small positive floors, as the config requires
        positive values: 1e-3 deg/√h, 1e-4 m/s/√h, 1e-3 deg/h, 1e-4 mg.
        """
        g_on = np.sqrt(_vec3(self.gyro_turn_on_mean_radps) ** 2 + _vec3(self.gyro_turn_on_sigma_radps) ** 2).max()
        a_on = np.sqrt(_vec3(self.acc_turn_on_mean_mps2) ** 2 + _vec3(self.acc_turn_on_sigma_mps2) ** 2).max()
        values = dict(
            gyro_arw_deg_rthr=max(self.gyro_wn_radps_rthz / DEG * 60.0, 1e-3),
            acc_vrw_mps_rthr=max(self.acc_wn_mps2_rthz * 60.0, 1e-4),
            gyro_bias_sigma_deg_per_h=max(self.gyro_bias_instability_radps / DEG_PER_H, 1e-3),
            acc_bias_sigma_mg=max(self.acc_bias_instability_mps2 / MG, 1e-4),
            bias_tau_s=self.bias_tau_s,
            gyro_turn_on_sigma_deg_per_h=max(g_on / DEG_PER_H, 1e-3),
            acc_turn_on_sigma_mg=max(a_on / MG, 1e-4),
            gyro_sf_sigma_ppm=float(_vec3(self.gyro_sf_sigma).max() * 1e6),
            acc_sf_sigma_ppm=float(_vec3(self.acc_sf_sigma).max() * 1e6),
            rate_hz=self.rate_hz,
        )
        values.update(overrides)
        return ImuNoiseConfig(**{k: float(v) for k, v in values.items()})

    def as_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


# --- grade presets ---------------------------------------------------------------------------------------------

PERFECT = ImuErrorModel(name="perfect", rate_hz=200.0, source="error-free IMU (exact increments)")

LN200 = ImuErrorModel(
    name="ln200", rate_hz=200.0,
    gyro_wn_radps_rthz=0.07 * DEG / 60.0,
    acc_wn_mps2_rthz=50e-6 * STANDARD_GRAVITY_MPS2,
    gyro_bias_instability_radps=0.1 * DEG_PER_H,
    acc_bias_instability_mps2=0.03 * MG,
    bias_tau_s=3600.0,
    gyro_turn_on_sigma_radps=1.0 * DEG_PER_H,
    acc_turn_on_sigma_mps2=0.3 * MG,
    gyro_sf_sigma=100e-6, acc_sf_sigma=300e-6,
    gyro_misalign_sigma_rad=100e-6, acc_misalign_sigma_rad=100e-6,
    gyro_quant_rad=2.0**-19, acc_quant_mps=2.0**-14,
    source=("Northrop Grumman LN-200 as in the thesis, Table 5-1 (NovAtel 2015g): gyro bias 1 deg/h, gyro SF "
            "100 ppm, ARW 0.07 deg/sqrt(h), accel SF 300 ppm, accel bias 0.3 mg (used as turn-on sigmas). Not in "
            "Table 5-1, assumed: accel white noise 50 ug/sqrt(Hz) (LN-200 product sheet class), bias instability "
            "one tenth of the turn-on figures with tau 3600 s, axis misalignment 0.1 mrad; 200 Hz and the "
            "NovAtel RAWIMU increment LSBs 2^-19 rad, 2^-14 m/s of the LN-200."),
)

HG4930 = ImuErrorModel(
    name="hg4930", rate_hz=100.0,
    gyro_wn_radps_rthz=0.04 * DEG / 60.0,
    acc_wn_mps2_rthz=0.03 / 60.0,
    gyro_bias_instability_radps=0.25 * DEG_PER_H,
    acc_bias_instability_mps2=0.025 * MG,
    bias_tau_s=3600.0,
    gyro_turn_on_sigma_radps=10.0 * DEG_PER_H,
    acc_turn_on_sigma_mps2=1.0 * MG,
    gyro_sf_sigma=300e-6, acc_sf_sigma=500e-6,
    gyro_misalign_sigma_rad=0.5e-3, acc_misalign_sigma_rad=0.5e-3,
    source=("Industrial MEMS, Honeywell HG4930 datasheet class (ADIS16465 is similar): ARW 0.04 deg/sqrt(h), "
            "VRW 0.03 m/s/sqrt(h), in-run bias instability 0.25 deg/h and 0.025 mg; assumed: turn-on bias "
            "10 deg/h and 1 mg, SF 300/500 ppm, misalignment 0.5 mrad, tau 3600 s; 100 Hz as the n380 logs."),
)

# thesis Table 6-2 values are in the phone frame x right, y forward, z up; FRD body: (y, x, -z)
_MOTOX_ACC_BIAS_FRD = (-0.383, 0.617, -0.057)
_MOTOX_GYRO_BIAS_FRD = (0.072, 0.016, -0.010)

MOTOX = ImuErrorModel(
    name="motox", rate_hz=1.0 / 0.0392,
    gyro_wn_radps_rthz=np.sqrt(1e-4),
    acc_wn_mps2_rthz=np.sqrt(1e-4),
    gyro_bias_instability_radps=np.sqrt(1e-10 * 14400.0 / 2.0),
    acc_bias_instability_mps2=np.sqrt(1e-10 * 14400.0 / 2.0),
    bias_tau_s=14400.0,
    gyro_turn_on_mean_radps=_MOTOX_GYRO_BIAS_FRD,
    acc_turn_on_mean_mps2=_MOTOX_ACC_BIAS_FRD,
    gyro_turn_on_sigma_radps=0.005,
    acc_turn_on_sigma_mps2=0.05,
    gyro_sf_sigma=(0.03, 0.03, 0.03), acc_sf_sigma=0.01,
    gyro_misalign_sigma_rad=0.01, acc_misalign_sigma_rad=0.01,
    gyro_lsb_radps=2000.0 * DEG / 32768.0, acc_lsb_mps2=8.0 * STANDARD_GRAVITY_MPS2 / 32768.0,
    dt_jitter_s=0.002, stamp_noise_s=0.001,
    source=("Moto-X smartphone, thesis Table 6-2 (open sky): dt 0.0392 s (25.5 Hz), turn-on biases accel "
            "(0.617, -0.383, 0.057) m/s^2 and gyro (0.016, 0.072, 0.010) rad/s in the phone frame (x right, "
            "y forward, z up; here in FRD) plus a random part of 0.05 m/s^2 / 0.005 rad/s per power cycle, "
            "correlation time 14400 s, noise densities 1e-4 (m/s^2)^2/Hz and (rad/s)^2/Hz, bias noise "
            "1e-10 -> Gauss-Markov sigma sqrt(q tau / 2), accel SF 0.01. The table's gyro 'SF' of 5.5 is not a "
            "physical scale-factor error (the gyros would read 6.5x); a 3 % gyro SF (smartphone MEMS sensitivity "
            "tolerance class) is used instead. Assumed: 1 % cross-axis misalignment, 16-bit registers at "
            "+-2000 deg/s and +-8 g, 2 ms sampling jitter and 1 ms time-stamp noise (thesis: the raw dt series "
            "was noisy), no dropped samples (the thesis's 'UI' sensor delay gave no gaps)."),
)

CONSUMER = ImuErrorModel(
    name="consumer", rate_hz=100.0,
    gyro_wn_radps_rthz=0.4 * DEG / 60.0,
    acc_wn_mps2_rthz=0.1 / 60.0,
    gyro_bias_instability_radps=10.0 * DEG_PER_H,
    acc_bias_instability_mps2=0.1 * MG,
    bias_tau_s=3600.0,
    gyro_turn_on_sigma_radps=3600.0 * DEG_PER_H,
    acc_turn_on_sigma_mps2=30.0 * MG,
    gyro_sf_sigma=0.02, acc_sf_sigma=0.01,
    gyro_misalign_sigma_rad=0.01, acc_misalign_sigma_rad=0.01,
    gyro_lsb_radps=2000.0 * DEG / 32768.0, acc_lsb_mps2=8.0 * STANDARD_GRAVITY_MPS2 / 32768.0,
    dt_jitter_s=0.0005, stamp_noise_s=0.00025,
    source=("Consumer MEMS datasheet class (Bosch BMI160, TDK ICM-42688), the same IMU as the 'consumer' grade of "
            "fgnav.config.profiles.GRADES: ARW 0.4 deg/sqrt(h), VRW 0.1 m/s/sqrt(h), in-run bias 10 deg/h and "
            "0.1 mg (tau 3600 s), zero-rate offset 1 deg/s and accel offset 30 mg (turn-on sigmas, zero mean), "
            "sensitivity tolerance 2 % / 1 %. Assumed as MOTOX: 1 % cross-axis misalignment, 16-bit registers at "
            "+-2000 deg/s and +-8 g, and its jitter-to-interval ratio (5 % / 2.5 %: 0.5 ms and 0.25 ms at 100 Hz). "
            "MOTOX is one phone's thesis filter tuning (ARW 34 deg/sqrt(h), offsets to 4 deg/s), far outside this "
            "class."),
)

GRADES: dict[str, ImuErrorModel] = {m.name: m for m in (PERFECT, LN200, HG4930, MOTOX, CONSUMER)}


def grade(name: str) -> ImuErrorModel:
    """The preset ``name`` (``perfect``, ``ln200``, ``hg4930``, ``motox``, ``consumer``)."""
    if name not in GRADES:
        raise ValueError(f"unknown IMU grade {name!r}; choose one of {sorted(GRADES)}")
    return GRADES[name]


# --- perfect IMU -----------------------------------------------------------------------------------------------

def perfect_increments(traj: Trajectory, t_s: np.ndarray, t_prev0_s: float | None = None,
                       n_nodes: int = N_QUADRATURE) -> tuple[np.ndarray, np.ndarray]:
    """Exact increments ``Δθ = ∫ ω_ib^b dt`` [rad] and ``Δv = ∫ f_ib^b dt`` [m/s] over ``(t[k-1], t[k]]``.

    Parameters
    ----------
    traj : the trajectory
    t_s : (n,) sample times [s], strictly increasing
    t_prev0_s : start of the first interval (default ``t[0] − (t[1] − t[0])``)
    n_nodes : Gauss-Legendre nodes per interval

    Returns
    -------
    dtheta_b : (n, 3) [rad]; dvel_b : (n, 3) [m/s]
    """
    t = np.asarray(t_s, float)
    if t_prev0_s is None:
        t_prev0_s = t[0] - (t[1] - t[0])
    edges = np.concatenate([[t_prev0_s], t])
    x, w = np.polynomial.legendre.leggauss(n_nodes)
    dtheta = np.empty((t.size, 3))
    dvel = np.empty((t.size, 3))
    step = max(_CHUNK // n_nodes, 1)
    for i0 in range(0, t.size, step):
        i1 = min(i0 + step, t.size)
        a = edges[i0:i1]
        b = edges[i0 + 1:i1 + 1]
        half = 0.5 * (b - a)
        nodes = (0.5 * (a + b))[:, None] + half[:, None] * x[None, :]
        kin = traj.kinematics(nodes.ravel())
        wts = (half[:, None] * w[None, :])[..., None]
        dtheta[i0:i0 + b.size] = np.sum(kin["omega_ib_b"].reshape(b.size, n_nodes, 3) * wts, axis=1)
        dvel[i0:i0 + b.size] = np.sum(kin["f_ib_b"].reshape(b.size, n_nodes, 3) * wts, axis=1)
    return dtheta, dvel


def imu_frame(t_s: np.ndarray, gyro_radps: np.ndarray, acc_mps2: np.ndarray) -> pd.DataFrame:
    """IMU DataFrame in the :mod:`fgnav.schema` layout."""
    df = pd.DataFrame({S.T: np.asarray(t_s, float)})
    for j, c in enumerate(S.GYRO):
        df[c] = gyro_radps[:, j]
    for j, c in enumerate(S.ACC):
        df[c] = acc_mps2[:, j]
    return df


def perfect_imu(traj: Trajectory, rate_hz: float, t_start_s: float | None = None,
                t_end_s: float | None = None) -> pd.DataFrame:
    """Error-free IMU at ``rate_hz`` over the trajectory: rows at ``t_start + k/rate`` (k ≥ 1), mean rates."""
    t0 = traj.t_start_s if t_start_s is None else t_start_s
    t1 = traj.t_end_s if t_end_s is None else t_end_s
    dt = 1.0 / rate_hz
    t = t0 + dt * np.arange(1, int(np.floor((t1 - t0) / dt + 1e-9)) + 1)
    dth, dv = perfect_increments(traj, t, t_prev0_s=t0)
    # divide by the intervals as stored (GPS seconds carry ~0.24 µs resolution), so rate × Δt(stamps) = increment
    dt_k = np.diff(np.concatenate([[t0], t]))[:, None]
    return imu_frame(t, dth / dt_k, dv / dt_k)


# --- errors ---------------------------------------------------------------------------------------------------

def _gauss_markov(rng, n: int, dt_s: float, sigma, tau_s: float) -> np.ndarray:
    """(n, 3) first-order Gauss-Markov sequence, steady-state sigma ``sigma``, started in steady state."""
    sigma = _vec3(sigma)
    if n == 0 or not np.any(sigma > 0):
        return np.zeros((n, 3))
    phi = np.exp(-dt_s / tau_s)
    drive = rng.standard_normal((n, 3)) * np.sqrt(1.0 - phi**2)
    drive[0] = rng.standard_normal(3)
    unit = lfilter([1.0], [1.0, -phi], drive, axis=0)  # x_k = φ x_{k-1} + d_k
    return unit * sigma


def _error_matrix(rng, sf_sigma, misalign_sigma: float) -> np.ndarray:
    """I + M with random scale factors on the diagonal and misalignment off it (Groves eq. 4.16)."""
    M = np.diag(rng.standard_normal(3) * _vec3(sf_sigma))
    off = rng.standard_normal((3, 3)) * misalign_sigma
    np.fill_diagonal(off, 0.0)
    return np.eye(3) + M + off


def _quantize_increments(inc: np.ndarray, lsb: float) -> np.ndarray:
    """Quantize increments with the residual carried forward: diff of the rounded running sum."""
    if lsb <= 0:
        return inc
    cum = np.round(np.cumsum(inc, axis=0) / lsb) * lsb
    return np.diff(cum, axis=0, prepend=np.zeros((1, inc.shape[1])))


def sample_times(model: ImuErrorModel, t_start_s: float, t_end_s: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """True sampling instants and reported stamps over (t_start, t_end] [s] for the model's rate and jitter.

    The true instants are ``t_start + k/rate + jitter`` (jitter clipped to ±0.2 / rate so the order is kept);
    the stamps add the stamp noise (clipped likewise). Both are strictly increasing.
    """
    dt = 1.0 / model.rate_hz
    n = int(np.floor((t_end_s - t_start_s) / dt - 0.5))
    k = np.arange(1, n + 1)
    tau = t_start_s + k * dt
    if model.dt_jitter_s > 0:
        tau = tau + np.clip(rng.standard_normal(n) * model.dt_jitter_s, -0.2 * dt, 0.2 * dt)
    stamps = tau.copy()
    if model.stamp_noise_s > 0:
        stamps = stamps + np.clip(rng.standard_normal(n) * model.stamp_noise_s, -0.2 * dt, 0.2 * dt)
    return tau, stamps


def simulate_imu(traj: Trajectory, model: ImuErrorModel, seed: int, t_start_s: float | None = None,
                 t_end_s: float | None = None) -> tuple[pd.DataFrame, dict]:
    """Synthesize the IMU of grade ``model`` along ``traj``, deterministic for ``seed``.

    Samples are taken at the model's rate (with its sampling jitter), the exact increments over the true
    intervals are computed (:func:`perfect_increments`) and corrupted by :func:`corrupt_imu`.

    Returns
    -------
    imu : IMU DataFrame (schema layout, body FRD), rows stamped with the (noisy) reported times
    info : the drawn error values (turn-on biases, scale-factor/misalignment matrices, dropped count) in SI
    """
    rng = np.random.default_rng(seed)
    t0 = traj.t_start_s if t_start_s is None else t_start_s
    t1 = traj.t_end_s if t_end_s is None else t_end_s
    tau, stamps = sample_times(model, t0, t1, rng)
    dth, dv = perfect_increments(traj, tau, t_prev0_s=t0)
    dt = np.diff(np.concatenate([[t0], tau]))
    perfect = imu_frame(tau, dth / dt[:, None], dv / dt[:, None])
    return corrupt_imu(perfect, model, rng, dt_s=dt, stamps_s=stamps)


def corrupt_imu(perfect: pd.DataFrame, model: ImuErrorModel, seed_or_rng, dt_s: np.ndarray | None = None,
                stamps_s: np.ndarray | None = None) -> tuple[pd.DataFrame, dict]:
    """Apply the error model to a perfect IMU (mean rates over the true intervals).

    Parameters
    ----------
    perfect : IMU DataFrame of exact mean rates, ``t_s`` = true sampling instants
    model : error model (its rate, jitter and stamp fields are not used here except ``drop_probability``)
    seed_or_rng : seed or ``numpy.random.Generator``
    dt_s : (n,) true interval lengths [s] (default: from ``t_s``, the first one = the second)
    stamps_s : (n,) reported time stamps (default ``t_s``)

    Returns
    -------
    imu, info : as :func:`simulate_imu`
    """
    rng = seed_or_rng if isinstance(seed_or_rng, np.random.Generator) else np.random.default_rng(seed_or_rng)
    tau = perfect[S.T].to_numpy(float)
    if dt_s is None:
        d = np.diff(tau)
        dt_s = np.concatenate([[d[0]], d]) if d.size else np.array([1.0 / model.rate_hz])
    dt = np.asarray(dt_s, float)
    stamps = tau if stamps_s is None else np.asarray(stamps_s, float)
    gyro = perfect[S.GYRO].to_numpy(float)
    acc = perfect[S.ACC].to_numpy(float)
    info: dict = {}
    dt_nom = float(np.median(dt))
    out = []
    for name, x, wn, bi, on_mean, on_sig, sf, mis in (
            ("gyro", gyro, model.gyro_wn_radps_rthz, model.gyro_bias_instability_radps,
             model.gyro_turn_on_mean_radps, model.gyro_turn_on_sigma_radps, model.gyro_sf_sigma,
             model.gyro_misalign_sigma_rad),
            ("acc", acc, model.acc_wn_mps2_rthz, model.acc_bias_instability_mps2, model.acc_turn_on_mean_mps2,
             model.acc_turn_on_sigma_mps2, model.acc_sf_sigma, model.acc_misalign_sigma_rad)):
        turn_on = _vec3(on_mean) + rng.standard_normal(3) * _vec3(on_sig)
        A = _error_matrix(rng, sf, mis)
        gm = _gauss_markov(rng, x.shape[0], dt_nom, bi, model.bias_tau_s)
        white = rng.standard_normal(x.shape) * (wn / np.sqrt(dt))[:, None]
        y = x @ A.T + turn_on + gm + white  # Groves eq. 4.16/4.17
        info[f"{name}_turn_on"] = turn_on
        info[f"{name}_error_matrix"] = A
        out.append(y)
    gyro, acc = out
    if model.gyro_quant_rad > 0:
        gyro = _quantize_increments(gyro * dt[:, None], model.gyro_quant_rad) / dt[:, None]
    if model.acc_quant_mps > 0:
        acc = _quantize_increments(acc * dt[:, None], model.acc_quant_mps) / dt[:, None]
    if model.gyro_lsb_radps > 0:
        gyro = np.round(gyro / model.gyro_lsb_radps) * model.gyro_lsb_radps
    if model.acc_lsb_mps2 > 0:
        acc = np.round(acc / model.acc_lsb_mps2) * model.acc_lsb_mps2
    keep = np.ones(tau.size, bool)
    if model.drop_probability > 0:
        keep[1:] = rng.random(tau.size - 1) >= model.drop_probability
    info["dropped_samples"] = int((~keep).sum())
    imu = S.validate_imu(imu_frame(stamps[keep], gyro[keep], acc[keep]), source=f"simulated IMU ({model.name})")
    return imu, info
