"""``labrig demo``: the main job on built-in defaults.

A simulated acquisition (277 rpm, 1 mm clearance, rigid steel-5mm coupler, 1 s = 4098 samples),
then its analysis: impacts scored against the simulator's truth and compared with the impact
rule, coupler strain, input torque — printed, plotted and written as an HTML report.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from labrig.analysis.pipeline import SessionAnalysis

from labrig.progress import ProgressLine, prepare_message


#: file that marks a folder as the demo's own: a rerun replaces the last demo's outputs there, nothing else
DEMO_MARKER = ".labrig-demo"


def check_demo_folder(output_dir: str | Path, *, force: bool = False) -> Path:
    """``output_dir`` if the demo may write there: new, empty, made by an earlier demo (it holds
    :data:`DEMO_MARKER`; the rerun replaces that demo's outputs), or ``force``. Otherwise a UsageError: the
    demo never replaces files it did not make without being told.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> check_demo_folder(d) == d
    True
    >>> _ = (d / "thesis.docx").write_text("mine")
    >>> check_demo_folder(d)
    Traceback (most recent call last):
    ...
    labrig.errors.UsageError: ... is not a demo folder (it holds thesis.docx); give --output-dir a new or empty folder, or --force to write into it
    """
    from labrig.errors import UsageError

    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} is a file, not a folder; give --output-dir a folder")
    if force or not out.exists() or (out / DEMO_MARKER).exists():
        return out
    foreign = sorted(p.name for p in out.iterdir())
    if foreign:
        raise UsageError(f"{out} is not a demo folder (it holds {', '.join(foreign[:3])}"
                         f"{', ...' if len(foreign) > 3 else ''}); give --output-dir a new or empty folder, "
                         "or --force to write into it")
    return out


def run_demo(output_dir: str | Path = "labrig-demo", *, duration_s: float = 1.0, fast: bool = False,
             echo: Callable[[str], None] = print, progress: bool | None = None, force: bool = False) -> dict:
    """Record a simulated session into ``output_dir`` and analyse it; returns the analysis summary.

    Its first line is printed before anything slow is imported or compiled; then the preparation stage and
    the progress line (``progress``: None = when stderr is a terminal) go to stderr. ``output_dir`` must be
    new, empty or an earlier demo's (:func:`check_demo_folder`) unless ``force``.
    """
    output_dir = check_demo_folder(output_dir, force=force)
    echo(f"labrig demo: recording {duration_s:g} s from the simulated rig (277 rpm, clearance 1.0 mm, steel-5mm)...")
    from labrig.acquisition import samples_of_duration

    samples_of_duration(duration_s)  # a bad duration is refused before the folder is made
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / DEMO_MARKER).write_text("written by labrig demo: a rerun replaces the demo's outputs here\n")
    session_path = output_dir / "demo-session.h5"
    for stale in (session_path, Path(str(session_path) + ".journal")):
        stale.unlink(missing_ok=True)
    bar = ProgressLine(progress)
    bar.stage(prepare_message())
    from labrig.acquisition import acquire
    from labrig.analysis.pipeline import analyse_session

    try:
        result = acquire(simulate=True, duration_s=duration_s, output=session_path, rate="max" if fast else "real",
                         handle_signals=True, progress=bar)
    finally:
        bar.close()
    pace = "as fast as the machine goes (--fast)" if fast else result.rate_text()
    echo(f"  session  {result.path}: {result.n_samples} samples at 0.244 ms, status {result.status}, "
         f"{len(result.gaps)} gap(s), {pace}")
    summary = analyse_session(session_path)
    for line in summary.text_lines():
        echo("  " + line)
    files = write_outputs(session_path, summary, output_dir)
    for label, path in files.items():
        echo(f"  {label:8s} {path}")
    return summary.as_dict()


def write_outputs(path_or_reader, summary: "SessionAnalysis", output_dir: str | Path) -> dict[str, Path]:
    """Write the overlay figure, the impacts plot and the HTML report for one session into ``output_dir``.

    Returns ``{label: path}`` (labels ``overlay``, ``impacts``, ``report``).
    """
    from labrig.analysis.overlay import plot_overlay
    from labrig.analysis.plots import plot_impacts
    from labrig.analysis.report import write_report

    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = Path(summary.path).stem or "session"
    files: dict[str, Path] = {}
    files["overlay"] = out / f"{stem}-overlay.png"
    plot_overlay(summary, path=files["overlay"])
    files["impacts"] = out / f"{stem}-impacts.png"
    plot_impacts(path_or_reader, summary, files["impacts"])
    files["report"] = write_report([summary], out / f"{stem}-report.html")
    return files
