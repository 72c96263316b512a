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


def outside_legend(ax, **kw):
    """The axes' legend beside them, right of the plot area, so that it never covers data."""
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="small", **kw)


def _finish(fig, ax, title: str | None, path, dpi: int):
    """Grid, legend and title of a single-axes figure (``ax`` None: leave the axes alone); save if asked."""
    if ax is not None:
        ax.grid(True, alpha=0.3)
        outside_legend(ax)
        if title:  # over the whole figure: the legend beside the axes would push an axes title off centre
            fig.suptitle(title, fontsize="medium")
    if path is not None:
        save_figure(fig, path, dpi=dpi)
    return fig


#: line styles of the named predictions, in order (impact rule, clearance model, truth, ...)
_PREDICTION_STYLES = ({"color": "tab:blue", "ls": "--"}, {"color": "tab:green", "ls": ":"},
                      {"color": "tab:purple", "ls": "-."}, {"color": "tab:brown", "ls": (0, (1, 3))})


def plot_acceleration(
    accel_m_s2: np.ndarray,
    *,
    fs: float = FS,
    sample_offset: int = 0,
    impacts=None,
    crank: CrankAngle | None = None,
    x_axis: str = "time",
    predicted_angles_deg: Sequence[float] | dict[str, Sequence[float]] | None = None,
    path: str | Path | None = None,
    dpi: int = 100,
    title: str | None = None,
    impact_label: str | None = None,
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
    predicted_angles_deg : sequence of float, or {prediction name: angles}, optional
        Predicted impact angles (deg), drawn as vertical lines on the crank-angle plot (and, with a crank,
        at the matching times on the time plot); each named prediction has its own style and legend entry
        ("predicted: <name>"); a bare sequence is labelled "predicted".
    path : str or Path, optional
        Save the figure there (png/svg/pdf by extension).
    impact_label : str, optional
        Legend text of the impact markers [``impacts (<number marked>)``].
    """
    a = np.asarray(accel_m_s2, dtype=float)
    if predicted_angles_deg is None or isinstance(predicted_angles_deg, dict):
        predictions = {f"predicted: {k}": v for k, v in (predicted_angles_deg or {}).items() if v is not None and len(v)}
    else:
        predictions = {"predicted": predicted_angles_deg}
    fig = new_figure()
    ax = fig.add_subplot()
    if x_axis == "time":
        t = (np.arange(a.size) + sample_offset) / fs
        ax.plot(t, a, lw=0.6, color="0.25", label="acceleration")
        ax.set_xlabel("time (s)")
        if impacts is not None and len(impacts):
            ax.plot(impacts.t_s, _signed_peaks(a, impacts.sample - sample_offset, int(round(0.002 * fs))), "v",
                    color="tab:red", ms=5, label=impact_label or f"impacts ({len(impacts)})")
        for (label, angles), style in zip(predictions.items(), _PREDICTION_STYLES) if crank is not None else ():
            pred = np.radians(np.asarray(angles, dtype=float))
            k = np.arange(np.floor(crank.angle_rad[0] / TWO_PI), np.ceil(crank.angle_rad[-1] / TWO_PI) + 1)
            targets = (TWO_PI * k[:, None] + pred[None, :]).ravel()
            targets = targets[(targets >= crank.angle_rad[0]) & (targets <= crank.angle_rad[-1])]
            t_pred = np.interp(targets, crank.angle_rad, t)
            for i, tp in enumerate(t_pred):  # loop over predicted events, not samples
                ax.axvline(tp, lw=0.9, label=label if i == 0 else None, **style)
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
                    color="tab:red", ms=5, label=impact_label or f"impacts ({len(impacts)})")
        for (label, angles), style in zip(predictions.items(), _PREDICTION_STYLES):
            for i, ang in enumerate(angles):
                ax.axvline(float(ang) % 360, lw=1.0, label=label if i == 0 else None, **style)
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
    # the frequency panel only when there is a frequency to show (an all-NaN column draws an empty panel)
    has_f = "dominant_frequency_Hz" in per_rev.columns and bool(per_rev["dominant_frequency_Hz"].notna().any())
    fig = new_figure(10.0, 6.0 if has_f else 4.5)
    axes = fig.subplots(2 if has_f else 1, 1, sharex=True, squeeze=False)[:, 0]
    ax = axes[0]
    rev = per_rev["revolution"].to_numpy()
    ax.plot(rev, per_rev["peak_tension_microstrain"], "o-", ms=3, color="tab:red", label="peak tension")
    ax.plot(rev, per_rev["peak_compression_microstrain"], "o-", ms=3, color="tab:blue", label="peak compression")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel("coupler strain (µε)")
    ax.grid(True, alpha=0.3)
    outside_legend(ax)
    if has_f:
        axes[1].plot(rev, per_rev["dominant_frequency_Hz"], "s", ms=3, color="tab:green")
        axes[1].set_ylabel("dominant frequency (Hz)")
        axes[1].grid(True, alpha=0.3)
    axes[-1].set_xlabel("revolution")
    if title:
        axes[0].set_title(title)
    return _finish(fig, None, None, path, dpi)


def plot_impacts(path_or_reader, analysis, path: str | Path | None = None, *, max_revolutions: int = 3,
                 dpi: int = 100) -> Figure:
    """Acceleration of the first complete revolutions of a session, its detected impacts and the predicted angles.

    The title names the window shown ("revolutions 1–3 of 68") and the session's impact count
    (:func:`labrig.analysis.impact_counts.impact_counts`); the marker legend says how many of them fall in
    the window. The predicted lines name their prediction (the impact rule, M_A sign changes; the clearance
    model the simulated devices run).

    Parameters
    ----------
    path_or_reader : session file or an open reader
    analysis : SessionAnalysis of that session
    path : figure file (png/svg/pdf), optional
    max_revolutions : complete revolutions shown (from the first index pulse)
    """
    from labrig.analysis.impact_counts import impact_counts, impacts_in_window
    from labrig.analysis.signals.cycles import clean_index_pulses, crank_angle

    if hasattr(path_or_reader, "read") and hasattr(path_or_reader, "channels"):
        reader, owned = path_or_reader, False
    else:
        from labrig.session import open_session

        reader, owned = open_session(path_or_reader), True
    try:
        fs = analysis.fs
        pulses = clean_index_pulses(reader.events("crank_index"))[0]
        start = int(pulses[0]) if pulses.size else 0
        n_shown = min(max_revolutions, pulses.size - 1) if pulses.size > 1 else 0
        stop = int(pulses[n_shown]) if n_shown else min(reader.n_samples, 4096)
        stop = max(stop, start + 16)
        a = reader.read("accel", start, stop)["accel"]
    finally:
        if owned:
            reader.close()
    crank = crank_angle(a.size, pulses, fs=fs, sample_offset=start, clean=False)
    sel = impacts_in_window(analysis, start, start + a.size)
    counts = impact_counts(analysis)
    c = analysis.conditions
    window = (f"revolutions 1–{n_shown} of {counts.n_revolutions}" if n_shown
              else f"first {a.size / fs:.2f} s (no complete revolution)")
    title = (f"{Path(analysis.path).name}: {c.get('speed_rpm')} rpm, {c.get('clearance_mm')} mm, {c.get('coupler')}\n"
             f"{window}; session: {counts.describe()}")
    predictions = {"impact rule (M_A sign changes)": analysis.predictions.get("impact_rule_deg"),
                   "clearance model": analysis.predictions.get("model_deg")}
    return plot_acceleration(a, fs=fs, sample_offset=start, impacts=analysis.impacts.take(sel), crank=crank,
                             predicted_angles_deg=predictions, path=path, dpi=dpi, title=title,
                             impact_label=f"impacts shown ({int(sel.sum())} of {counts.detected})")
