"""The ``ekf`` backend: the thesis's loosely-coupled e-frame error-state EKF with feedback, and ``ekf-rts``.

Per epoch of :func:`fgnav.models.stream.iter_epochs`: propagate (e-frame mechanization of every IMU sub-step and the
covariance, one numba loop per segment), update (every measurement linearised with the shared models of
:mod:`fgnav.models.measurements`, gated, robustly weighted, applied in one Joseph-form update), feedback of the
error estimate into the nominal state. ``ekf-rts`` adds a Rauch–Tung–Striebel backward pass in error-state form.

Modules, by concern:

- :mod:`.kernel` — the numba propagation kernel (mechanization, Φ, Q_k, scale-factor regressor);
- :mod:`.filter` — nominal state, initial covariance, :class:`_Filter` (propagation wrapper, measurement update,
  ZUPT/ZARU rest logic, gate-run resets, divergence checks, restart); the maths of the update and the constraint
  rules are described there;
- :mod:`.rts` — the RTS backward pass;
- :mod:`.output` — Solution frames, covariance blocks, ``info``, invalid rows, innovations;
- :mod:`.traj_kernel` — the numba kernel of the state-to-solution conversion (LLA, NED, Euler angles, sigmas
  through the Euler-angle Jacobian), row by row;
- :mod:`.imu_output` — the IMU-rate output window (``ekf.output = "imu"``);
- :mod:`.estimator` — :class:`EkfEstimator` (the step API of :mod:`fgnav.backends.api`: calibration pass,
  divergence re-alignment) and ``run`` / ``run_rts`` / ``filter_and_smoother``.

The aiding constants (divergence thresholds, ``REINIT_GAP_S``), :class:`DivergenceWarning` and
:func:`robust_weight` live in :mod:`fgnav.aiding.policy` and are re-exported here.
"""

from ...aiding.policy import REINIT_GAP_S, DivergenceWarning, robust_weight
from .estimator import EkfEstimator, filter_and_smoother, online_estimator, run, run_rts
from .filter import gnss_err_cov_ecef

__all__ = ["EkfEstimator", "online_estimator", "run", "run_rts", "filter_and_smoother", "robust_weight", "REINIT_GAP_S",
           "DivergenceWarning", "gnss_err_cov_ecef"]
