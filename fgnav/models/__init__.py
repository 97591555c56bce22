"""Measurement and constraint models shared by every backend, the stillness detector and the epoch stream.

- :mod:`fgnav.models.world` — the Earth-fixed frame a backend works in (ECEF or a local NED anchor).
- :mod:`fgnav.models.measurements` — GNSS position/velocity (lever arm incl. ω×l), ZUPT, NHC (mounting angles,
  NHC point), height, external heading: each ``linearize(nav, calib, world) -> Linearized(residual, jac, cov)``.
- :mod:`fgnav.models.stillness` — IMU stillness detector.
- :mod:`fgnav.models.stream` — ``iter_epochs(dataset, cfg, t_start_s)``: IMU segment + measurements per epoch.
- :mod:`fgnav.models.installation` — starting lever arm, mounting, NHC point and their provenance.
"""
