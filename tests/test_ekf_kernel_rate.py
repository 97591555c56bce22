"""The EKF kernel's angular rate at an epoch (the lever-arm velocity R (ω_eb × l) of a GNSS velocity update)."""

import numpy as np
import pytest

from fgnav.backends.ekf.kernel import _rate_at_end

#: a rate varying linearly in time: ω(t) = W0 + W1 t [rad/s, rad/s²] (figure-8 transition scale)
W0 = np.array([0.05, -0.02, 0.3])
W1 = np.array([0.01, 0.03, -0.14])
#: exact for a linear rate up to float rounding [rad/s]
ATOL_RATE_RADPS = 1e-12


@pytest.mark.parametrize("dts", [np.full(4, 0.005), np.array([0.005, 0.005, 0.00485, 0.00015]),
                                 np.array([0.01, 0.004])])
def test_rate_at_segment_end_is_exact_for_a_linear_rate(dts):
    """Mean rates over the sub-steps (Δθ / Δt of a linear ω) give ω at the segment's end exactly, also for unequal
    sub-steps; the last mean alone lags by W1 Δt/2 (up to 3.5e-4 rad/s here, far outside the tolerance)."""
    edges = np.concatenate([[0.0], np.cumsum(dts)])
    means = W0 + W1 * 0.5 * (edges[:-1] + edges[1:])[:, None]   # (1/Δt) ∫ ω dt of a linear ω: its mid value
    w_out = np.zeros(3)
    _rate_at_end(w_out, means[-1] * dts[-1], means[-2], dts)
    np.testing.assert_allclose(w_out, W0 + W1 * edges[-1], atol=ATOL_RATE_RADPS)


def test_one_step_segment_keeps_its_mean():
    w_out = np.zeros(3)
    _rate_at_end(w_out, W0 * 0.005, np.full(3, 99.0), np.array([0.005]))
    np.testing.assert_allclose(w_out, W0, atol=ATOL_RATE_RADPS)
