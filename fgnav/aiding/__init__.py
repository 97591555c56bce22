"""The one aiding policy (gating, robust weights, gate-run resets, divergence) for every backend."""

from .policy import (DIVERGED_POS_SIGMA_M, DIVERGED_VEL_SIGMA_MPS, DIVERGENCE_WINDOW_S, MIN_ROBUST_WEIGHT,  # noqa: F401
                     REINIT_GAP_S, DivergenceWarning, book_gate_reset, robust_weight)
