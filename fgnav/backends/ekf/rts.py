"""The ``ekf-rts`` backward pass: a Rauch–Tung–Striebel smoother in error-state form over the filter's epochs.

The forward pass (``rts=True``) stores, per epoch, the predicted and updated covariances P⁻, P⁺, the segment
transition matrix Φ_seg and the applied correction c (:class:`fgnav.backends.ekf.filter._Record`). Backward:

    e_k = A_k (c_{k+1} + e_{k+1}),   A_k = P⁺_k Φ_segᵀ (P⁻_{k+1})⁻¹,   P^s_k = P⁺_k + A_k (P^s_{k+1} − P⁻_{k+1}) A_kᵀ,

smoothed state = filtered nominal ⊕ e_k. Smoothed output is at the epochs. The pass does not smooth across a
re-initialisation or a gate-run reset: the forward pass stores Φ = 0 at such a boundary.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from ...ins.error_model import Layout
from .filter import Nominal, _Record


def smooth(rec: _Record, layout: Layout) -> tuple[list[Nominal], np.ndarray]:
    """RTS backward pass over the stored epochs (module docstring): smoothed nominal states (one per epoch) and
    their pos/vel/att covariance blocks (n_epochs, 9, 9) [ECEF, m², (m/s)², rad²]."""
    n_ep = len(rec.t)
    e = np.zeros(layout.n)
    Ps = rec.P_upd[-1].copy()
    noms = [None] * n_ep
    Pbs = np.empty((n_ep, 9, 9))
    noms[-1] = rec.nom[-1]
    Pbs[-1] = Ps[:9, :9]
    for k in range(n_ep - 2, -1, -1):
        Pf = rec.P_upd[k]
        Pp = rec.P_pred[k + 1]
        Phi = rec.Phi[k + 1]
        # A = Pf Φᵀ Pp⁻¹  (Pp symmetric PD)
        cf = cho_factor(Pp)
        A = cho_solve(cf, Phi @ Pf).T
        e = A @ (rec.dx[k + 1] + e)
        Ps = Pf + A @ (Ps - Pp) @ A.T
        Ps = 0.5 * (Ps + Ps.T)
        nom = rec.nom[k].copy()
        nom.apply(e, layout)
        noms[k] = nom
        Pbs[k] = Ps[:9, :9]
    return noms, Pbs


__all__ = ["smooth"]
