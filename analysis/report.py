"""One self-contained HTML report (figures embedded as base64 PNG) for one session or a campaign.

``write_report(paths_or_analyses, output_html)``: per session the conditions, data quality (gaps,
saturation, index pulses), impacts (+ score against the truth, predicted vs detected angles), strain, torque and
the overlay figure; with several sessions also the campaign table and comparison grids.
"""
from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from labrig import __version__
from labrig.analysis.campaign import (analyse_campaign, campaign_table, plot_clearance_grid, plot_coupler_comparison,
                                      plot_strain_grid)
from labrig.analysis.impact_counts import impact_counts
from labrig.analysis.session_meta import KIND_LABELS, session_meta
from labrig.errors import LabrigError


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return f'<img alt="figure" src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">'


def _fmt(v) -> str:
    """A table cell for people: numbers to 4 digits, nothing as "—", yes/no, a dict as "key value; ..."."""
    if v is None:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return "—" if not np.isfinite(v) else f"{v:.4g}"
    if isinstance(v, dict):
        return "; ".join(f"{html.escape(str(k).replace('_', ' '))} {_fmt(x)}" for k, x in v.items()) or "—"
    return html.escape(str(v))


def _joined(*values) -> str:
    """Several values in one cell ("500, 2, 5"); "—" when none is known."""
    return "—" if all(v is None for v in values) else ", ".join(_fmt(v) for v in values)


#: the campaign table's column headings (units in brackets)
COLUMN_TITLES = {"coupler": "coupler", "clearance_mm": "clearance (mm)", "speed_rpm": "speed (rpm)",
                 "peak_accel_m_s2": "peak |a| (m/s²)", "impacts_per_revolution": "impacts / rev",
                 "peak_tension_microstrain": "peak tension (µε)", "peak_compression_microstrain": "peak compression (µε)",
                 "peak_strain_microstrain": "peak |strain| (µε)", "peak_torque_Nm": "peak torque (N·m)",
                 "precision": "precision", "recall": "recall", "n_revolutions": "revolutions", "kind": "kind",
                 "path": "file"}


def _campaign_html(df) -> str:
    """The campaign table as HTML: readable headings, formatted cells, the file by name (full path as a tooltip)."""
    head = "".join(f"<th>{html.escape(COLUMN_TITLES.get(c, c.replace('_', ' ')))}</th>" for c in df.columns)
    rows = []
    for rec in df.to_dict(orient="records"):
        cells = []
        for c, v in rec.items():
            if c == "path":
                cells.append(f"<td title='{html.escape(str(v))}'>{html.escape(Path(str(v)).name)}</td>")
            else:
                cells.append(f"<td>{_fmt(v)}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f"<div class='wide'><table class='campaign'><tr>{head}</tr>{''.join(rows)}</table></div>"


def _table(rows: list[tuple]) -> str:
    return "<table>" + "".join("<tr><th>" + html.escape(str(k)) + "</th><td>" + _fmt(v) + "</td></tr>"
                               for k, v in rows) + "</table>"


def _session_section(a, reader=None) -> str:
    from labrig.analysis.overlay import plot_overlay

    c = a.conditions
    q = a.quality
    s = a.impact_summary
    parts = [f"<h2>{html.escape(Path(a.path).name)}</h2>"]
    try:
        meta = session_meta(a.path)
    except (LabrigError, OSError):  # an analysis of a session no longer at its path: what the analysis knows
        meta = {"kind_label": KIND_LABELS[a.kind], "operator": None, "notes": None, "created_utc": None}
    parts.append("<h3>Session</h3>" + _table([
        ("kind", meta["kind_label"]), ("created (UTC)", meta["created_utc"]), ("operator", meta["operator"]),
        ("notes", meta["notes"]), ("file", a.path)]))
    parts.append("<h3>Conditions</h3>" + _table([
        ("speed (rpm)", c.get("speed_rpm")), ("clearance (mm)", c.get("clearance_mm")), ("coupler", c.get("coupler")),
        ("duration (s)", a.duration_s), ("revolutions", a.crank.get("n_revolutions")),
        ("mean speed (rpm)", a.crank.get("mean_speed_rpm")), ("crank angle", a.crank.get("angle"))]))
    parts.append("<h3>Data quality</h3>" + _table(
        [("status", q.get("status")), ("gaps", f"{q['n_gaps']} ({q['gap_samples']} samples, {q['gap_fraction']:.3%})"),
         ("index pulses missed / doubled", f"{q['index_pulses_missed']} / {q['index_pulses_spurious']}"),
         ("revolutions kept / partial (with a gap)", f"{q['revolutions_kept']} of {q['revolutions_seen']} / "
                                                      f"{q['revolutions_partial']}"),
         ("impact slots unknown (in a gap)", q["impact_slots_unknown"]),
         ("impacts dropped near the record's ends", q["impacts_dropped_near_edges"])]
        + [(f"saturation {k}", f"{v:.3%}") for k, v in q["saturation_fraction"].items()]))
    n = impact_counts(a)
    rows = [("impacts detected", n.detected),
            (f"impacts in the {n.n_revolutions} complete revolutions", n.in_complete_revolutions),
            ("impacts per revolution", n.per_revolution),
            ("peak |a| median / max (m/s²)", f"{_fmt(s['peak_m_s2']['median'])} / {_fmt(s['peak_m_s2']['max'])}"),
            ("peak |a| of the signal (m/s²)", s.get("peak_accel_m_s2")),
            ("detected angle clusters (deg)", ", ".join(f"{x:.1f}" for x in s.get("cluster_angles_deg", [])) or "none"),
            ("impact rule angles (deg)", ", ".join(f"{x:.1f}" for x in a.predictions.get("impact_rule_deg", [])) or "none"),
            ("clearance model angles (deg)", ", ".join(f"{x:.1f}" for x in (a.predictions.get("model_deg") or [])) or "none")]
    if a.predictions.get("truth_deg") is not None:
        rows.append(("truth angles (deg)", ", ".join(f"{x:.1f}" for x in a.predictions.get("truth_deg", [])) or "none"))
    if a.score is not None:
        rows += [("precision", a.score["precision"]), ("recall", a.score["recall"]),
                 ("matched / true / detected", f"{a.score['matched']} / {a.score['n_true']} / {a.score['n_detected']}")]
    parts.append("<h3>Impacts</h3>" + _table(rows))
    if a.strain.get("source"):
        st = a.strain
        b = st.get("bridge") or {}
        parts.append("<h3>Strain</h3>" + _table([
            ("source", st["source"]), ("peak tension (µε)", st["peak_tension_microstrain"]),
            ("peak compression (µε)", st["peak_compression_microstrain"]),
            ("dominant frequency (Hz)", st.get("dominant_frequency_Hz")), ("bridge", b.get("type")),
            ("zero (V)", b.get("zero_V")), ("gain, GF, excitation (V)", _joined(b.get("gain"), b.get("gauge_factor"), b.get("excitation_V")))]))
    if a.torque.get("source"):
        t = a.torque
        parts.append("<h3>Torque and speed</h3>" + _table([
            ("source", t["source"]), ("peak (N·m)", t["peak_Nm"]), ("min (N·m)", t["min_Nm"]), ("mean (N·m)", t["mean_Nm"]),
            ("constants", t.get("constants")), ("speed fluctuation (mean)", a.speed.get("mean_fluctuation"))]))
    try:
        parts.append("<h3>Measured vs model</h3>" + _png(plot_overlay(a)))
    except LabrigError as exc:
        parts.append(f"<p>overlay not drawn: {html.escape(str(exc))}</p>")
    return "\n".join(parts)


def write_report(paths_or_analyses: Sequence, output_html: str | Path, *, progress: Callable[[str], None] | None = None,
                 **analyse_kw) -> Path:
    """Write one self-contained HTML report; returns its path. ``progress(path)`` is called as each session's
    analysis begins."""
    items = list(paths_or_analyses)
    analyses = [x for x in items if hasattr(x, "impact_summary")]
    if len(analyses) != len(items):
        analyses = analyse_campaign(items, progress=progress, **analyse_kw)
    body = [f"<h1>labrig analysis report</h1><p>{len(analyses)} session(s), labrig {html.escape(__version__)}</p>"]
    if len(analyses) > 1:
        df = campaign_table(analyses)
        body.append("<h2>Campaign</h2>" + _campaign_html(df))
        for fn in (plot_clearance_grid, plot_coupler_comparison, plot_strain_grid):
            fig = fn(analyses)
            if fig is not None:
                body.append(_png(fig))
    body += [_session_section(a) for a in analyses]
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse;margin:0.5em 0}"
             "th,td{border:1px solid #ccc;padding:2px 8px;text-align:left;font-size:small}img{max-width:100%}"
             ".wide{overflow-x:auto;max-width:100%}table.campaign{width:100%}"
             "table.campaign th{max-width:7em;vertical-align:bottom}table.campaign td{overflow-wrap:break-word}")
    doc = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>labrig report</title><style>{style}</style>"
           f"</head><body>{''.join(body)}</body></html>")
    out = Path(output_html)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(doc, encoding="utf-8")
    return out


__all__ = ["write_report"]
