"""Many sessions -> one table of conditions vs results, and the thesis' comparison grids as figures.

:func:`campaign_table` analyses sessions (paths, folders or glob patterns) with
:func:`labrig.analysis.pipeline.analyse_session` and returns a pandas DataFrame with one row per session:
``coupler, clearance_mm, speed_rpm, peak_accel_m_s2, impacts_per_revolution, peak_tension_microstrain,
peak_compression_microstrain, peak_strain_microstrain, peak_torque_Nm, precision, recall, n_revolutions, kind, path``
(``kind``: recorded, simulated or model, :mod:`labrig.analysis.session_meta`).

Figures (whatever subset the sessions allow; each returns None when there is nothing to draw):

* :func:`plot_clearance_grid` — acceleration cycle for the three clearances, one panel per (coupler, speed);
* :func:`plot_coupler_comparison` — rigid (steel-5mm) vs each flexible coupler at the same speed and clearance;
* :func:`plot_strain_grid` — strain cycle per coupler for the three speeds.
"""
from __future__ import annotations

import glob
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from labrig.analysis.pipeline import analyse_session
from labrig.analysis.plots import new_figure, outside_legend, save_figure
from labrig.errors import UsageError

RIGID_COUPLER = "steel-5mm"
COLUMNS = ("coupler", "clearance_mm", "speed_rpm", "peak_accel_m_s2", "impacts_per_revolution",
           "peak_tension_microstrain", "peak_compression_microstrain", "peak_strain_microstrain", "peak_torque_Nm",
           "precision", "recall", "n_revolutions", "kind", "path")


def expand_paths(items: Iterable[str | Path]) -> list[Path]:
    """Session files from paths, folders (``*.h5`` inside) and glob patterns; UsageError if none."""
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            out.extend(sorted(p.glob("*.h5")))
        elif any(ch in str(item) for ch in "*?["):
            out.extend(Path(x) for x in sorted(glob.glob(str(item))))
        else:
            out.append(p)
    seen, unique = set(), []
    for p in out:
        if p not in seen:
            seen.add(p)
            unique.append(p)
    if not unique:
        raise UsageError(f"no session files found in {', '.join(map(str, items))}")
    return unique


def row_of(analysis) -> dict:
    """One campaign-table row of a SessionAnalysis."""
    c = analysis.conditions
    st, tq, s = analysis.strain, analysis.torque, analysis.impact_summary
    tens = st.get("peak_tension_microstrain", np.nan) if st.get("source") else np.nan
    comp = st.get("peak_compression_microstrain", np.nan) if st.get("source") else np.nan
    return {
        "coupler": c.get("coupler"), "clearance_mm": float(c.get("clearance_mm", np.nan)),
        "speed_rpm": float(c.get("speed_rpm", np.nan)),
        "peak_accel_m_s2": s.get("peak_accel_m_s2", np.nan),
        "impacts_per_revolution": s.get("impacts_per_revolution", np.nan),
        "peak_tension_microstrain": tens, "peak_compression_microstrain": comp,
        "peak_strain_microstrain": float(np.nanmax([abs(tens), abs(comp)])) if np.isfinite([tens, comp]).any() else np.nan,
        "peak_torque_Nm": tq.get("peak_Nm", np.nan) if tq.get("source") else np.nan,
        "precision": analysis.score["precision"] if analysis.score else np.nan,
        "recall": analysis.score["recall"] if analysis.score else np.nan,
        "n_revolutions": analysis.crank.get("n_revolutions", 0), "kind": analysis.kind, "path": analysis.path,
    }


def analyse_campaign(items: Iterable[str | Path], *, progress: Callable[[str], None] | None = None, **kw) -> list:
    """SessionAnalysis of every session (``kw`` go to analyse_session); ``progress(path)`` is called as each begins."""
    out = []
    for p in expand_paths(items):
        if progress is not None:
            progress(str(p))
        out.append(analyse_session(p, **kw))
    return out


def campaign_table(items_or_analyses: Sequence, **kw) -> pd.DataFrame:
    """Conditions vs results, one row per session, sorted by coupler, clearance, speed."""
    analyses = [a for a in items_or_analyses if hasattr(a, "impact_summary")]
    if len(analyses) != len(items_or_analyses):
        analyses = analyse_campaign(items_or_analyses, **kw)
    df = pd.DataFrame([row_of(a) for a in analyses], columns=list(COLUMNS))
    return df.sort_values(["coupler", "clearance_mm", "speed_rpm"], kind="stable").reset_index(drop=True)


def _by(analyses, **cond) -> list:
    out = []
    for a in analyses:
        c = a.conditions
        if all((c.get(k) == v) if isinstance(v, str) else np.isclose(float(c.get(k, np.nan)), v) for k, v in cond.items()):
            out.append(a)
    return out


def _grid(n: int, width: float = 5.0, height: float = 3.2):
    ncol = min(n, 3)
    nrow = int(np.ceil(n / ncol))
    fig = new_figure(max(width * ncol, 8.0), max(height * nrow + 0.5, 4.5))
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def _distinct(analyses, labels: list[str]) -> list[str]:
    """Legend labels with the file name added where two sessions would share one (a model session marked)."""
    out = []
    for a, label in zip(analyses, labels):
        if labels.count(label) > 1:
            label += f" — {Path(a.path).name}"
        out.append(label + (" (model)" if getattr(a, "kind", "") == "model" else ""))
    return out


def _curve(ax, a, key: str, label: str, **kw) -> None:
    pr = a.profiles.get(key)
    if pr is not None:
        ax.plot(pr["angle_deg"], pr["mean"], label=label, **kw)


def _finish(fig: Figure, axes, ylabel: str, title: str, path) -> Figure:
    for ax in axes:
        ax.set_xlabel("crank angle (deg)")
        ax.set_ylabel(ylabel)
        ax.set_xlim(0, 360)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            outside_legend(ax)
    fig.suptitle(title, fontsize="medium")
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_clearance_grid(analyses, path=None) -> Figure | None:
    """Acceleration cycle mean for each clearance, one panel per (coupler, speed) with >= 1 session."""
    keys = sorted({(a.conditions.get("coupler"), float(a.conditions.get("speed_rpm"))) for a in analyses})
    if not keys:
        return None
    fig, axes = _grid(len(keys))
    for ax, (cpl, spd) in zip(axes, keys):
        group = sorted(_by(analyses, coupler=cpl, speed_rpm=spd), key=lambda a: float(a.conditions.get("clearance_mm")))
        for a, label in zip(group, _distinct(group, [f"{float(a.conditions.get('clearance_mm')):g} mm" for a in group])):
            _curve(ax, a, "accel", label, lw=0.8)
        ax.set_title(f"{cpl}, {spd:g} rpm", fontsize="small")
    return _finish(fig, axes, "follower acceleration (m/s²)", "Follower acceleration: clearances compared", path)


def plot_coupler_comparison(analyses, path=None, clearance_mm: float | None = None) -> Figure | None:
    """Rigid vs each flexible coupler, one panel per (flexible coupler, speed, clearance) that has a rigid session at
    the same speed and clearance (``clearance_mm``: only that clearance); None when no such pair exists."""
    keys = []
    for a in analyses:
        c = a.conditions
        if c.get("coupler") in (None, RIGID_COUPLER) or c.get("speed_rpm") is None or c.get("clearance_mm") is None:
            continue
        spd, cl = float(c.get("speed_rpm")), float(c.get("clearance_mm"))
        if clearance_mm is not None and not np.isclose(cl, clearance_mm):
            continue
        if _by(analyses, coupler=RIGID_COUPLER, speed_rpm=spd, clearance_mm=cl):
            keys.append((c.get("coupler"), spd, cl))
    keys = sorted(set(keys))
    if not keys:
        return None
    fig, axes = _grid(len(keys))
    for ax, (cpl, spd, cl) in zip(axes, keys):
        for a in _by(analyses, coupler=RIGID_COUPLER, speed_rpm=spd, clearance_mm=cl)[:1]:
            _curve(ax, a, "accel", f"{RIGID_COUPLER} (rigid) — {Path(a.path).name}", lw=0.8, color="0.3")
        for a in _by(analyses, coupler=cpl, speed_rpm=spd, clearance_mm=cl)[:1]:
            _curve(ax, a, "accel", f"{cpl} — {Path(a.path).name}", lw=0.8, color="tab:red")
        ax.set_title(f"{cpl}, {spd:g} rpm, {cl:g} mm", fontsize="small")
    return _finish(fig, axes, "follower acceleration (m/s²)", "Rigid vs flexible coupler at the same speed and clearance", path)


def plot_strain_grid(analyses, path=None) -> Figure | None:
    """Strain cycle mean per coupler (one panel each), one curve per speed (all clearances with that coupler
    at the panel's most common clearance)."""
    with_strain = [a for a in analyses if "strain" in a.profiles]
    couplers = sorted({a.conditions.get("coupler") for a in with_strain})
    if not couplers:
        return None
    fig, axes = _grid(len(couplers))
    for ax, cpl in zip(axes, couplers):
        group = _by(with_strain, coupler=cpl)
        cl = pd.Series([float(a.conditions.get("clearance_mm")) for a in group]).mode().iloc[0]
        same = sorted(_by(group, clearance_mm=cl), key=lambda a: float(a.conditions.get("speed_rpm")))
        for a, label in zip(same, _distinct(same, [f"{float(a.conditions.get('speed_rpm')):g} rpm" for a in same])):
            _curve(ax, a, "strain", label, lw=0.8)
        ax.set_title(f"{cpl}, clearance {cl:g} mm", fontsize="small")
    return _finish(fig, axes, "coupler strain (µε)", "Coupler strain per coupler and speed", path)


def write_campaign_figures(analyses, output_dir: str | Path, stem: str = "campaign") -> dict[str, Path]:
    """Write whichever comparison grids the sessions allow as PNG; returns {label: path}."""
    out = Path(output_dir)
    files = {}
    for label, fn in (("clearances", plot_clearance_grid), ("couplers", plot_coupler_comparison),
                      ("strain", plot_strain_grid)):
        path = out / f"{stem}-{label}.png"
        if fn(analyses, path=path) is not None:
            files[label] = path
    return files


__all__ = ["campaign_table", "analyse_campaign", "expand_paths", "row_of", "plot_clearance_grid",
           "plot_coupler_comparison", "plot_strain_grid", "write_campaign_figures", "COLUMNS"]
