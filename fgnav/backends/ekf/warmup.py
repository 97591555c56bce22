"""Compile (or load from numba's disk cache) every numba kernel a run uses, ahead of the first run: ``fgnav
warm-up`` (the README's setup command runs it after installing). A first run after an install compiles them
otherwise, inside its timing stage ``compile``; afterwards numba loads them from its cache in a fraction of a
second.

The kernels: the EKF propagation (:func:`fgnav.backends.ekf.kernel._propagate`, one specialisation: the argument
types of :meth:`fgnav.backends.ekf.filter._Filter.warm_up`, whatever the state size) and the output conversion
(:func:`fgnav.backends.ekf.traj_kernel.convert_rows`, float32 and float64 covariance blocks).
"""

from __future__ import annotations

import time

import numpy as np

#: error-state size of the dummy call (any size compiles the same specialisation)
N_STATES = 15


def kernel_args(n: int = N_STATES) -> tuple:
    """Arguments of :func:`~fgnav.backends.ekf.kernel._propagate` with the types a run passes: a one-sub-step
    segment at rest, nothing stored."""
    from . import kernel as kern  # noqa: PLC0415 (deferred: numba loads only here)

    v3 = np.zeros
    nom = (np.array([6378137.0, 0.0, 0.0]), v3(3), np.array([1.0, 0.0, 0.0, 0.0]), v3(3), v3(3), v3(3), v3(3))
    par = np.zeros(kern.N_PAR)
    par[kern.PAR_N_CORE], par[kern.PAR_TAU_B_S], par[kern.PAR_TAU_S_S] = n, 3600.0, 3600.0
    seg = (np.full(1, 1e-3), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1, np.int64), np.zeros(1))
    mem = (v3(3), v3(3), v3(3), v3(6), v3(7))
    out = (np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 4)), np.zeros((1, 3, 3, 3), np.float32))
    return nom, np.eye(n), np.zeros(n), par, seg, mem, np.eye(n), out


def warm_up_kernels() -> float:
    """Compile or load every kernel (module docstring); returns the CPU seconds it took."""
    from .kernel import _propagate  # noqa: PLC0415 (deferred: numba loads only here)
    from .output import warm_up_traj  # noqa: PLC0415 (as above)

    t0 = time.process_time()
    _propagate(*kernel_args())
    warm_up_traj(True, True)
    return time.process_time() - t0


__all__ = ["kernel_args", "warm_up_kernels"]
