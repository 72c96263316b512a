"""``labrig analyze ...`` and ``labrig report``: session analysis from the command line.

Mounted by :mod:`labrig.cli`: ``analyze_app`` as the ``analyze`` group (commands ``impacts``, ``strain``,
``overlay``, ``compare``) and :func:`report_command` as ``labrig report``. Errors are raised as
:class:`labrig.errors.UsageError` / :class:`labrig.errors.AnalysisError` / :class:`labrig.errors.SessionFormatError`
(one line; the main CLI maps them to exit codes 2 / 1 / 2).
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from labrig._json import dumps
from labrig.cli_options import force_option, new_output
from labrig.cli_options import check_plot as _check_plot
from labrig.errors import UsageError

analyze_app = typer.Typer(no_args_is_help=True, add_completion=False,
                          help="Analyse sessions: impacts, strain, measured-vs-model overlays, campaign comparison.")

FileArg = typer.Argument(..., help="Session file (.h5).")
JsonOpt = typer.Option(False, "--json", help="Print one JSON document.")
PlotOpt = typer.Option(None, "--plot", help="Also write a figure (PNG, SVG or PDF by extension).")
ChunkOpt = typer.Option(None, "--chunk-samples", help="Samples read per chunk (memory bound) [analyse_session's "
                        "default: 2**17 for a full analysis, 2**18 for impacts alone: 1 h in ~230-260 MB; 2**20 took 460 MB].")
ForceOpt = force_option()
ProgressOpt = typer.Option(None, "--progress/--no-progress", help="Progress on stderr [on when stderr is a terminal].")


def _echo_json(data) -> None:
    typer.echo(dumps(data, indent=2, sort_keys=False))


def _with_progress(files, enabled: Optional[bool], run):
    """``run(on_item)`` with "analysing k/n: FILE, ETA" on stderr as each session begins."""
    from labrig.analysis.campaign import expand_paths
    from labrig.progress import ItemProgress

    line = ItemProgress("analysing", len(expand_paths([str(f) for f in files])), enabled)
    try:
        return run(line)
    finally:
        line.close()


def _partial(file: str | Path) -> bool:
    """Warn (one line on stderr) when ``file`` is still being recorded; True then (its data is partial)."""
    from labrig.session import recording_warning

    warning = recording_warning(file)
    if warning:
        typer.echo(f"warning: {warning}", err=True)
    return warning is not None


def _analyse(file: Path, chunk_samples: int | None):
    """(analysis, partial): the analysis of ``file`` and whether the session was still being recorded."""
    from labrig.analysis.pipeline import analyse_session

    partial = _partial(file)
    analysis = analyse_session(file, **({} if chunk_samples is None else {"chunk_samples": chunk_samples}))
    for warning in analysis.warnings:
        typer.echo(f"warning: {warning}", err=True)
    return analysis, partial


@analyze_app.command("impacts")
def impacts_command(file: Path = FileArg, as_json: bool = JsonOpt, plot: Optional[Path] = PlotOpt,
                    chunk_samples: Optional[int] = ChunkOpt, force: bool = ForceOpt) -> None:
    """Detect impacts; score them against the truth of simulated sessions; compare with the impact rule."""
    from labrig.analysis.impact_counts import impact_counts

    _check_plot(plot, force)
    a, partial = _analyse(file, chunk_samples)
    d = a.as_dict()
    if plot is not None:
        from labrig.analysis.plots import plot_impacts

        plot_impacts(file, a, plot)
    counts = impact_counts(a)
    if as_json:
        keys = ("path", "conditions", "impacts", "impacts_per_revolution", "impact_summary",
                "per_revolution_impact_counts", "predicted_impact_angles_deg", "model_impact_angles_deg",
                "predictions", "score", "crank", "quality")
        _echo_json({**{k: d[k] for k in keys if k in d and (k != "score" or d[k] is not None)},
                    "impact_counts": counts.as_dict(), "partial": partial})
        return
    s = a.impact_summary
    typer.echo(f"{file}: {counts.describe()}")
    for c in s["clusters"]:
        typer.echo(f"  cluster at {c['angle_deg']:6.1f} deg (std {c['std_deg']:.1f}): {c['per_revolution']:.2f}/rev, "
                   f"peak |a| mean {c['peak_mean_m_s2']:.0f}, max {c['peak_max_m_s2']:.0f} m/s^2")
    rule = ", ".join(f"{x:.1f}" for x in d["predicted_impact_angles_deg"]) or "none"
    model = ", ".join(f"{x:.1f}" for x in (d["model_impact_angles_deg"] or [])) or "none"
    typer.echo(f"  predicted angles (deg): impact rule {rule}; clearance model {model}")
    if a.score is not None:
        sc = a.score
        typer.echo(f"  score against truth: precision {sc['precision']:.3f}, recall {sc['recall']:.3f} "
                   f"({sc['matched']} matched of {sc['n_true']} true, {sc['n_detected']} detected)")
    if plot is not None:
        typer.echo(f"  plot {plot}")


@analyze_app.command("strain")
def strain_command(file: Path = FileArg, as_json: bool = JsonOpt, plot: Optional[Path] = PlotOpt,
                   chunk_samples: Optional[int] = ChunkOpt, force: bool = ForceOpt) -> None:
    """Coupler strain: bridge volts to microstrain with the recorded calibration, per-revolution peaks."""
    from labrig.errors import AnalysisError

    _check_plot(plot, force)
    a, partial = _analyse(file, chunk_samples)
    st = a.strain
    if not st.get("source"):
        raise AnalysisError(f"{file}: no strain channel (strain_bridge in V or strain in microstrain)")
    if plot is not None:
        from labrig.analysis.plots import plot_strain_per_revolution

        plot_strain_per_revolution(st["per_revolution"], path=plot, title=f"{file.name}: coupler strain per revolution")
    d = a.as_dict()
    if as_json:
        out = {"path": d["path"], "conditions": d["conditions"], **d["strain"],
               "per_revolution": {k: v for k, v in st["per_revolution"].to_dict(orient="list").items()},
               "partial": partial}

        _echo_json((out))
        return
    b = st["bridge"] or {}
    typer.echo(f"{file}: strain from {st['source']} ({b.get('type')}), {len(st['per_revolution'])} revolutions")
    typer.echo(f"  peak tension {st['peak_tension_microstrain']:.1f} microstrain, peak compression "
               f"{st['peak_compression_microstrain']:.1f} microstrain, dominant frequency {st['dominant_frequency_Hz']:.1f} Hz")
    if st["source"] == "bridge":
        typer.echo(f"  bridge: gain {b['gain']:g}, excitation {b['excitation_V']:g} V, GF {b['gauge_factor']:g}, "
                   f"R_G {b['gauge_resistance_ohm']:g} ohm, R_L {b['lead_resistance_ohm']:g} ohm, zero {b['zero_V']:.4f} V "
                   f"({b['zero_method']}; recorded offset {b.get('recorded_zero_offset_V')})")


@analyze_app.command("overlay")
def overlay_command(file: Path = FileArg,
                    plot: Path = typer.Option(Path("overlay.png"), "--plot", help="Figure to write (PNG, SVG or PDF)."),
                    chunk_samples: Optional[int] = ChunkOpt, force: bool = ForceOpt, as_json: bool = JsonOpt) -> None:
    """Measured vs model over crank angle: acceleration, strain, torque, predicted impact angles."""
    from labrig.analysis.overlay import model_for, overlay_summary, plot_overlay

    _check_plot(plot, force)
    a, partial = _analyse(file, chunk_samples)
    model = model_for(a)
    plot_overlay(a, path=plot, model=model)
    if as_json:
        _echo_json({**overlay_summary(a, model), "plot": str(plot), "partial": partial})
        return
    typer.echo(f"{plot}")


#: why each comparison figure of `analyze compare` can be missing
_NOT_DRAWN = {
    "clearances": "no session with a crank speed and coupler",
    "couplers": "it needs a rigid steel-5mm session and a flexible-coupler session at the same speed and clearance",
    "strain": "no session has a strain channel",
}


@analyze_app.command("compare")
def compare_command(files: List[Path] = typer.Argument(..., help="Session files, folders or glob patterns."),
                    csv: Optional[Path] = typer.Option(None, "--csv", help="Write the table as CSV."),
                    plot: Optional[Path] = typer.Option(None, "--plot", help="Comparison grid figure(s); '-clearances', "
                                                        "'-couplers', '-strain' are added before the extension."),
                    as_json: bool = JsonOpt, force: bool = ForceOpt, progress: Optional[bool] = ProgressOpt) -> None:
    """Many sessions: conditions vs peak acceleration, impacts per revolution, peak strain, peak torque."""
    from labrig.analysis.campaign import analyse_campaign, campaign_table, plot_clearance_grid, \
        plot_coupler_comparison, plot_strain_grid

    _check_plot(plot, write=False)  # the suffix: the figures have derived names, checked below
    for label in (("clearances", "couplers", "strain") if plot is not None else ()):
        new_output(plot.with_name(f"{plot.stem}-{label}{plot.suffix}"), force=force, option="--plot")
    if csv is not None:
        new_output(csv, force=force, option="--csv")
    analyses = _with_progress(files, progress, lambda on_item: analyse_campaign([str(f) for f in files], progress=on_item))
    df = campaign_table(analyses)
    partial = [p for p in df["path"] if _partial(p)] if "path" in df else []
    if csv is not None:
        csv.parent.mkdir(parents=True, exist_ok=True)
        df.to_csv(csv, index=False)
    written = []
    if plot is not None:
        for label, fn in (("clearances", plot_clearance_grid), ("couplers", plot_coupler_comparison),
                          ("strain", plot_strain_grid)):
            target = plot.with_name(f"{plot.stem}-{label}{plot.suffix}")
            if fn(analyses, path=target) is not None:
                written.append(target)
            else:
                typer.echo(f"note: {label} figure not drawn: {_NOT_DRAWN[label]}", err=True)
    if as_json:

        _echo_json(({"sessions": df.to_dict(orient="records"), "plots": [str(p) for p in written],
                     "partial": partial}))
        return
    typer.echo(df.to_string(index=False, float_format=lambda v: f"{v:.4g}"))  # the path tells duplicate conditions apart
    for p in written:
        typer.echo(f"plot {p}")
    if csv is not None:
        typer.echo(f"csv {csv}")


def report_command(files: List[Path] = typer.Argument(..., help="Session files, folders or glob patterns."),
                   output: Path = typer.Option(Path("report.html"), "--output", "-o", help="HTML file to write."),
                   force: bool = ForceOpt, progress: Optional[bool] = ProgressOpt) -> None:
    """One self-contained HTML report (figures embedded) for one session or a campaign."""
    from labrig.analysis.report import write_report

    if output.suffix.lower() not in (".html", ".htm"):
        raise UsageError(f"the report is HTML; give --output a .html name, not '{output.name}'")
    new_output(output, force=force)
    from labrig.analysis.campaign import expand_paths

    for f in expand_paths([str(f) for f in files]):
        _partial(f)  # one warning line per session still being recorded: the report shows what it had
    path = _with_progress(files, progress, lambda on_item: write_report([str(f) for f in files], output, progress=on_item))
    typer.echo(f"{path}")


__all__ = ["analyze_app", "report_command", "impacts_command", "strain_command", "overlay_command", "compare_command"]
