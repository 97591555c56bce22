"""Overlay figures for ``fgnav compare``: every backend's errors on one set of axes."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .. import schema as S  # noqa: E402
from ..types import Dataset  # noqa: E402

COLOURS = {"gnss": "0.6", "ekf": "tab:green", "ekf-rts": "tab:olive", "isam2": "tab:blue", "batch": "tab:purple"}


def _save(fig, path: Path) -> Path:
    from ..util import atomic_open

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb", encoding=None) as f:
        fig.savefig(f, format="png", dpi=150)
    plt.close(fig)
    return path


def _shade_outages(ax, dataset: Dataset) -> None:
    for k, (a, b) in enumerate(dataset.outages):
        ax.axvspan(a - dataset.t_display0_s, b - dataset.t_display0_s, color="tab:red", alpha=0.12, lw=0,
                   label="GNSS outage" if k == 0 else None)


def overlay_figures(errors: dict[str, pd.DataFrame], dataset: Dataset, out_dir: str | Path) -> list[Path]:
    """Horizontal/up error, velocity error and attitude error of every backend against time.

    ``errors`` maps backend name -> error frame (:func:`fgnav.evaluation.metrics.solution_errors`).
    Returns the PNG paths written (atomically) into ``out_dir``.
    """
    out_dir = Path(out_dir)
    files = []
    t0 = dataset.t_display0_s

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, err in errors.items():
        t = err[S.T].to_numpy() - t0
        hz = np.hypot(err["north_m"], err["east_m"])
        axes[0].plot(t, hz, lw=0.8, color=COLOURS.get(name), label=name)
        axes[1].plot(t, err["up_m"], lw=0.8, color=COLOURS.get(name), label=name)
    for ax in axes:
        _shade_outages(ax, dataset)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("horizontal error [m]")
    axes[0].set_yscale("symlog", linthresh=1.0)
    axes[1].set_ylabel("up error [m]")
    axes[1].set_xlabel("time [s from display zero]")
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[0].set_title(f"{dataset.name}: position error by backend")
    fig.tight_layout()
    files.append(_save(fig, out_dir / "overlay_position.png"))

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, q, label in zip(axes, ["roll_deg", "pitch_deg", "heading_deg"], ["roll", "pitch", "heading"]):
        for name, err in errors.items():
            if q in err and np.isfinite(err[q]).any():
                ax.plot(err[S.T].to_numpy() - t0, err[q], lw=0.8, color=COLOURS.get(name), label=name)
        _shade_outages(ax, dataset)
        ax.set_ylabel(f"{label} error [deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[0].set_title(f"{dataset.name}: attitude error by backend")
    axes[-1].set_xlabel("time [s from display zero]")
    fig.tight_layout()
    files.append(_save(fig, out_dir / "overlay_attitude.png"))

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for name, err in errors.items():
        v = np.sqrt(err["vel_north_mps"] ** 2 + err["vel_east_mps"] ** 2 + err["vel_up_mps"] ** 2)
        if np.isfinite(v).any():
            ax.plot(err[S.T].to_numpy() - t0, v, lw=0.8, color=COLOURS.get(name), label=name)
    _shade_outages(ax, dataset)
    ax.set_yscale("log")
    ax.set_ylabel("|velocity error| [m/s]")
    ax.set_xlabel("time [s from display zero]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=3)
    fig.tight_layout()
    files.append(_save(fig, out_dir / "overlay_velocity.png"))
    return files
