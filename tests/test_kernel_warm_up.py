"""``fgnav warm-up`` compiles the numba kernels a run uses (fgnav.backends.ekf.warmup): the same argument types as
the filter's own warm-up call, for every state layout and output setting, so a run after it compiles nothing."""

from __future__ import annotations

import numba
import pytest

from fgnav.backends.ekf import EkfEstimator, filter as ekf_filter
from fgnav.backends.ekf.warmup import kernel_args, warm_up_kernels
from fgnav.cli import main
from fgnav.config import Config, replace
from fgnav.ins.alignment import align
from test_graph_sim import TACTICAL, simulate_drive


@pytest.fixture(scope="module")
def drive():
    return simulate_drive(duration_s=40.0, seed=3)


@pytest.mark.parametrize("backend, output, states", [("ekf", "gnss", 15), ("ekf-rts", "imu", 21)])
def test_warm_up_has_the_argument_types_of_a_run(drive, monkeypatch, backend, output, states):
    seen = []
    monkeypatch.setattr(ekf_filter, "_propagate", lambda *args: seen.append(numba.typeof(args)))
    cfg = Config(backend=backend, imu=TACTICAL)
    cfg = replace(cfg, ekf=replace(cfg.ekf, output=output, n_states=states))
    est = EkfEstimator(drive, cfg, rts=backend == "ekf-rts")
    est.start(align(drive, cfg))
    assert seen and set(seen) == {numba.typeof(kernel_args())}


def test_warm_up_command_runs(capsys):
    assert main(["warm-up"]) == 0
    assert "CPU s" in capsys.readouterr().out
    assert warm_up_kernels() >= 0.0
