"""Simulator: continuous-time trajectories, exact IMU synthesis with grade presets, GNSS synthesis.

- :mod:`fgnav.sim.trajectory` — :class:`Trajectory` (quintic splines of position and attitude), built from
  segments (:func:`from_segments`, :func:`car_drive`) or fitted to a reference (:func:`from_reference`).
- :mod:`fgnav.sim.imu` — exact increments (:func:`perfect_imu`), the error model (:class:`ImuErrorModel`,
  :func:`simulate_imu`, :func:`corrupt_imu`) and the grade presets ``perfect``, ``ln200``, ``hg4930``, ``motox``.
- :mod:`fgnav.sim.gnss` — fixes at the antenna (:func:`simulate_fixes`), phone mode, :func:`degrade_fixes`, the
  real-error transplant (:func:`error_series`, :func:`transplant_errors`) and :func:`fix_error_stats`.

- :mod:`fgnav.sim.faults` — fault injectors; :mod:`fgnav.sim.motion` — walking step cycle and a mounted sensor;
  :mod:`fgnav.sim.scenarios` — the randomized scenarios of the issue-13 campaign (``scenario(seed)``).

The benchmark sets themselves are loaded by :mod:`fgnav.datasets.synthetic` from ``configs/<name>.toml``;
``bench/generate_sets.py`` writes them in KF-GINS text formats.
"""

from .gnss import GNSS_MODELS, GnssErrorModel, degrade_fixes, error_series, simulate_fixes, transplant_errors
from .imu import GRADES, ImuErrorModel, corrupt_imu, grade, perfect_imu, simulate_imu
from .trajectory import Trajectory, car_drive, from_reference, from_segments

__all__ = ["Trajectory", "from_segments", "from_reference", "car_drive", "ImuErrorModel", "GRADES", "grade",
           "perfect_imu", "simulate_imu", "corrupt_imu", "GnssErrorModel", "GNSS_MODELS", "simulate_fixes",
           "degrade_fixes", "error_series", "transplant_errors"]
