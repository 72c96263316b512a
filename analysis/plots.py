"""Plot helpers for the analysis results (matplotlib, headless).

Figures are built with the object-oriented API (``matplotlib.figure.Figure`` on an Agg canvas), so they
never need a display and never touch pyplot's global state. ``path`` saves by extension (png, svg, pdf).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from labrig.analysis.signals.cycles import FS, TWO_PI, CrankAngle, CycleTable
from labrig.errors import AnalysisError, UsageError

SAVE_FORMATS = ("png", "svg", "pdf")


def new_figure(width_in: float = 10.0, height_in: float = 5.0) -> Figure:
    """A figure on an Agg canvas (works headless)."""
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path, *, dpi: int = 100) -> Path:
    """Save a figure; the format follows the extension (png, svg or pdf)."""
    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if ext not in SAVE_FORMATS:
        raise UsageError(f"cannot save a plot as '{path.suffix}'; use one of .png, .svg, .pdf")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format=ext, dpi=dpi)
    return path


def _angle_line(angle_deg: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Insert NaN where the wrapped angle jumps back, so a line plot does not draw across 360 -> 0."""
    wraps = np.flatnonzero(np.diff(angle_deg) < 0) + 1
    return np.insert(angle_deg, wraps, np.nan), np.insert(y.astype(float), wraps, np.nan)


def _signed_peaks(a: np.ndarray, local_idx: np.ndarray, half_width: int) -> np.ndarray:
    """Signed value of max |a| within +-half_width samples of each index (where the marker belongs)."""
    offs = np.arange(-half_width, half_width + 1)
    cand = np.clip(np.asarray(local_idx)[:, None] + offs[None, :], 0, a.size - 1)
    return a[cand[np.arange(cand.shape[0]), np.argmax(np.abs(a[cand]), axis=1)]]


def _finish(fig, ax, title: str | None, path, dpi: int):
    """Grid, legend and title of a single-axes figure (``ax`` None: leave the axes alone); save if asked."""
    if ax is not None:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
        if title:
            ax.set_title(title)
    if path is not None:
        save_figure(fig, path, dpi=dpi)
    return fig


def plot_acceleration(
    accel_m_s2: np.ndarray,
    *,
    fs: float = FS,
    sample_offset: int = 0,
    impacts=None,
    crank: CrankAngle | None = None,
    x_axis: str = "time",
    predicted_angles_deg: Sequence[float] | None = None,
    path: str | Path | None = None,
    dpi: int = 100,
    title: str | None = None,
) -> Figure:
    """Follower acceleration vs time or crank angle, detected impacts marked, predicted angles as lines.

    Parameters
    ----------
    accel_m_s2 : array
        Acceleration (m/s^2) of samples ``sample_offset ...``.
    impacts : ImpactTable, optional
        Detected impacts (marked with their raw peak value).
    crank : CrankAngle, optional
        Needed for ``x_axis="crank_angle"``; covers the same samples.
    x_axis : {"time", "crank_angle"}
    predicted_angles_deg : sequence of float, optional
        Predicted impact angles (deg), drawn as vertical lines on the crank-angle plot (and, with a crank,
        at the matching times on the time plot).
    path : str or Path, optional
        Save the figure there (png/svg/pdf by extension).
    """
    a = np.asarray(accel_m_s2, dtype=float)
    fig = new_figure()
    ax = fig.add_subplot()
    if x_axis == "time":
        t = (np.arange(a.size) + sample_offset) / fs
        ax.plot(t, a, lw=0.6, color="0.25", label="acceleration")
        ax.set_xlabel("time (s)")
        if impacts is not None and len(impacts):
            ax.plot(impacts.t_s, _signed_peaks(a, impacts.sample - sample_offset, int(round(0.002 * fs))), "v",
                    color="tab:red", ms=5, label=f"impacts ({len(impacts)})")
        if predicted_angles_deg is not None and crank is not None:
            pred = np.radians(np.asarray(predicted_angles_deg, dtype=float))
            k = np.arange(np.floor(crank.angle_rad[0] / TWO_PI), np.ceil(crank.angle_rad[-1] / TWO_PI) + 1)
            targets = (TWO_PI * k[:, None] + pred[None, :]).ravel()
            targets = targets[(targets >= crank.angle_rad[0]) & (targets <= crank.angle_rad[-1])]
            t_pred = np.interp(targets, crank.angle_rad, t)
            for i, tp in enumerate(t_pred):  # loop over predicted events, not samples
                ax.axvline(tp, color="tab:blue", lw=0.8, ls="--", label="predicted" if i == 0 else None)
    elif x_axis == "crank_angle":
        if crank is None or crank.angle_rad.shape != a.shape:
            raise AnalysisError("a crank-angle plot needs a CrankAngle covering the same samples")
        deg = np.degrees(np.mod(crank.angle_rad, TWO_PI))
        x, y = _angle_line(deg, a)
        ax.plot(x, y, lw=0.5, color="0.25", alpha=0.7, label="acceleration")
        ax.set_xlabel("crank angle (deg)")
        ax.set_xlim(0, 360)
        if impacts is not None and len(impacts):
            ax.plot(impacts.crank_angle_deg, _signed_peaks(a, impacts.sample - sample_offset, int(round(0.002 * fs))), "v",
                    color="tab:red", ms=5, label=f"impacts ({len(impacts)})")
        for i, ang in enumerate(predicted_angles_deg or []):
            ax.axvline(float(ang) % 360, color="tab:blue", lw=1.0, ls="--", label="predicted" if i == 0 else None)
    else:
        raise UsageError(f"x_axis must be 'time' or 'crank_angle', got {x_axis!r}")
    ax.set_ylabel("follower acceleration (m/s²)")
    return _finish(fig, ax, title, path, dpi)


def plot_cycle_average(
    table: CycleTable,
    *,
    ylabel: str = "follower acceleration (m/s²)",
    show_cycles: int = 20,
    predicted_angles_deg: Sequence[float] | None = None,
    path: str | Path | None = None,
    dpi: int = 100,
    title: str | None = None,
) -> Figure:
    """Cycle average ± one standard deviation (cycle-to-cycle spread) over crank angle."""
    if table.n_revolutions == 0:
        raise AnalysisError("no complete revolution to plot; record at least two index pulses apart")
    fig = new_figure()
    ax = fig.add_subplot()
    ang = table.angle_deg
    if show_cycles:
        ax.plot(ang, table.matrix[:show_cycles].T, lw=0.3, color="0.7")
    ax.fill_between(ang, table.mean - table.std, table.mean + table.std, color="tab:orange", alpha=0.35,
                    label="± 1 std over revolutions")
    ax.plot(ang, table.mean, color="tab:red", lw=1.2, label=f"mean of {table.n_revolutions} revolutions")
    for i, a in enumerate(predicted_angles_deg or []):
        ax.axvline(float(a) % 360, color="tab:blue", ls="--", lw=1.0, label="predicted" if i == 0 else None)
    ax.set_xlabel("crank angle (deg)")
    ax.set_ylabel(ylabel)
    ax.set_xlim(0, 360)
    return _finish(fig, ax, title, path, dpi)


def plot_strain_per_revolution(
    per_rev: pd.DataFrame,
    *,
    path: str | Path | None = None,
    dpi: int = 100,
    title: str | None = None,
) -> Figure:
    """Peak tension / compression microstrain per revolution (from ``strain_per_revolution``) and, if present,
    the dominant strain frequency per revolution."""
    need = {"revolution", "peak_tension_microstrain", "peak_compression_microstrain"}
    if not need <= set(per_rev.columns):
        raise AnalysisError(f"per-revolution strain table lacks columns {sorted(need - set(per_rev.columns))}")
    has_f = "dominant_frequency_Hz" in per_rev.columns
    fig = new_figure(10.0, 6.0 if has_f else 4.5)
    axes = fig.subplots(2 if has_f else 1, 1, sharex=True, squeeze=False)[:, 0]
    ax = axes[0]
    rev = per_rev["revolution"].to_numpy()
    ax.plot(rev, per_rev["peak_tension_microstrain"], "o-", ms=3, color="tab:red", label="peak tension")
    ax.plot(rev, per_rev["peak_compression_microstrain"], "o-", ms=3, color="tab:blue", label="peak compression")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel("coupler strain (µε)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    if has_f:
        axes[1].plot(rev, per_rev["dominant_frequency_Hz"], "s", ms=3, color="tab:green")
        axes[1].set_ylabel("dominant frequency (Hz)")
        axes[1].grid(True, alpha=0.3)
    axes[-1].set_xlabel("revolution")
    if title:
        axes[0].set_title(title)
    return _finish(fig, None, None, path, dpi)
