"""Trajectory transforms for the scenario generator: walking dynamics and a rigidly mounted sensor.

Both sample an existing :class:`~fgnav.sim.trajectory.Trajectory` on a regular grid, change the samples and fit
new interpolating quintic splines through them (:func:`resampled`). The result is again an exact trajectory: the
IMU is synthesized from the new splines, so truth and IMU stay consistent by construction; the grid only decides
how closely the new splines follow the intended motion (50 Hz against ≤ 2 Hz content: far below a millimetre).

- :func:`walking` adds the step cycle of a walking person to a slow segment trajectory: a vertical bounce and a
  forward surge at the step frequency, a lateral sway at half of it, and pitch / roll oscillations, all scaled
  by the speed (zero at a standstill);
- :func:`mounted` moves the IMU to a point ``p_v`` of the vehicle and turns it by a mounting ``R_v_b``
  (IMU body -> vehicle): ``r_imu = r_v + R_t_v p_v``, ``R_t_b = R_t_v R_v_b``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

from ..constants import DEG
from ..rotations import R_to_euler, euler_to_R
from .trajectory import SPLINE_DEGREE, Trajectory

#: grid of the resampled splines [s]
RESAMPLE_DT_S = 0.02


def _grid(traj: Trajectory, dt_s: float = RESAMPLE_DT_S) -> np.ndarray:
    n = max(int(np.ceil((traj.t_end_s - traj.t_start_s) / dt_s)), SPLINE_DEGREE + 1)
    return np.linspace(traj.t_start_s, traj.t_end_s, n + 1)


def resampled(traj: Trajectory, t_s: np.ndarray, pos_t_m: np.ndarray, euler_rad: np.ndarray,
              info: dict) -> Trajectory:
    """A trajectory through samples of the tangent-frame position (n, 3) [m] and z-y-x Euler angles (n, 3) [rad]
    at ``t_s`` (n,), with the anchor of ``traj``; the heading is unwrapped first."""
    eul = np.array(euler_rad, float)
    eul[:, 2] = np.unwrap(eul[:, 2])
    pos_spline = make_interp_spline(t_s, pos_t_m, k=SPLINE_DEGREE)
    euler_spline = make_interp_spline(t_s, eul, k=SPLINE_DEGREE)
    return Trajectory(pos_spline, euler_spline, traj.anchor_lla, info={**traj.info, **info})


@dataclass(frozen=True)
class Gait:
    """Step cycle of a walker (amplitudes at full walking speed ``speed_mps``).

    step_hz : step frequency [Hz] (one step = one foot; the sway repeats every two steps)
    bounce_m, surge_m, sway_m : vertical, forward and lateral displacement amplitudes [m]
    pitch_deg, roll_deg : body pitch (at the step frequency) and roll (half of it) amplitudes [deg]
    speed_mps : walking speed the amplitudes refer to; below it they scale with the speed
    """

    step_hz: float
    bounce_m: float
    surge_m: float
    sway_m: float
    pitch_deg: float
    roll_deg: float
    speed_mps: float

    def vertical_acc_amplitude_mps2(self) -> float:
        """Peak vertical acceleration of the bounce at full speed: A (2π f)² [m/s²]."""
        return self.bounce_m * (2.0 * np.pi * self.step_hz) ** 2


def walking(traj: Trajectory, gait: Gait) -> Trajectory:
    """``traj`` (a slow segment trajectory, heading = course) with the step cycle of ``gait`` added.

    Offsets in the tangent frame (≈ local NED over a walk): ``e(t) = v_h(t) / v_walk``, ``φ = 2π f t``;
    down ``−A_b e cos φ``, forward ``A_s e sin φ``, right ``A_w e sin(φ/2)``; pitch ``+P e sin(φ + π/3)``,
    roll ``+R e sin(φ/2)``.
    """
    t = _grid(traj)
    pos = traj.pos_spline(t)
    vel = traj.pos_spline(t, 1)
    eul = traj.euler_spline(t)
    env = np.hypot(vel[:, 0], vel[:, 1]) / gait.speed_mps
    phi = 2.0 * np.pi * gait.step_hz * (t - t[0])
    psi = eul[:, 2]
    fwd = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=1)
    right = np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=1)
    down = np.array([0.0, 0.0, 1.0])
    pos = (pos + (gait.surge_m * env * np.sin(phi))[:, None] * fwd
           + (gait.sway_m * env * np.sin(0.5 * phi))[:, None] * right
           - (gait.bounce_m * env * np.cos(phi))[:, None] * down)
    eul = eul.copy()
    eul[:, 1] += gait.pitch_deg * DEG * env * np.sin(phi + np.pi / 3.0)
    eul[:, 0] += gait.roll_deg * DEG * env * np.sin(0.5 * phi)
    return resampled(traj, t, pos, eul, {"source": "segments + walking", "step_hz": gait.step_hz})


def mounted(traj: Trajectory, R_v_b: np.ndarray, p_v_m) -> Trajectory:
    """The trajectory of an IMU at ``p_v_m`` (3,) in the vehicle frame (FRD, from the point ``traj`` describes),
    turned by the mounting ``R_v_b`` (3, 3), IMU body -> vehicle: ``r = r_v + R_t_v p_v``, ``R_t_b = R_t_v R_v_b``."""
    t = _grid(traj)
    eul_v = traj.euler_spline(t)
    R_t_v = euler_to_R(eul_v[:, 0], eul_v[:, 1], eul_v[:, 2])
    pos = traj.pos_spline(t) + R_t_v @ np.asarray(p_v_m, float)
    eul = R_to_euler(R_t_v @ np.asarray(R_v_b, float))
    return resampled(traj, t, pos, eul, {"source": traj.info.get("source", "") + " + mounting"})
