"""Issue 14 items 2-4: progress that tells the truth, one impact count everywhere, figures that say what they show."""
from __future__ import annotations

import io
import json
import math
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from labrig.acquisition import Progress
from labrig.cli import app
from labrig.progress import ItemProgress, ProgressLine, format_progress, prepare_message

runner = CliRunner()


# ------------------------------------------------------------------------------------------- progress
def _snap(n, rpm=float("nan")):
    return Progress(n_samples=n, target_samples=4098, elapsed_s=0.0, crank_rpm=rpm, rate_hz=float("nan"),
                    gaps=0, lost_samples=0, corrupt_frames=0)


def test_progress_line_never_shows_nan_and_counts_the_rate_from_the_first_sample():
    clock = iter([14.5, 15.0, 15.5]).__next__  # 14.5 s of preparation before the first sample
    out = io.StringIO()
    line = ProgressLine(True, stream=out, clock=clock)
    line(_snap(1000))                # first sample(s) arrive
    line(_snap(3049, rpm=277.0))     # 2049 samples in 0.5 s later
    text = out.getvalue()
    assert "nan" not in text.lower(), text
    assert "crank — rpm" in text
    last = text.split("\r")[-1]
    assert "4098 samples/s" in last, last  # not 3049 / 15 s = 203 samples/s
    assert "ETA 0 s" in last and "crank 277.0 rpm" in last


@pytest.mark.parametrize("seconds", [0.4, 2.5])
def test_a_device_that_starts_late_is_reported_at_its_clock_rate_not_as_a_slow_daq(tmp_path, seconds):
    """The DAQ's first sample arrives 0.5 s after ``start`` (still preparing), then what its clock took meanwhile
    as fast as the pty carries it, then real time. Counted from ``start`` (or over the backlog) the rate was not
    the device's: 2.5 s reported ~4500 samples/s before the fix (the backlog counted), now the clock's rate."""
    from fakedevice import FakeDevice

    from labrig.acquisition import acquire
    from labrig.acquisition_result import CLOCK_HZ

    with FakeDevice(late_start_s=0.5, frame=32) as dev:
        result = acquire(port=dev.path, duration_s=seconds, output=tmp_path / "late.h5", handle_signals=False)
    assert result.status == "complete" and result.n_samples == round(seconds * CLOCK_HZ)
    text = result.rate_text()
    assert "below its" not in text, text
    assert 0.45 < result.first_sample_delay_s < 0.9, result.first_sample_delay_s
    if seconds < 0.5:  # it ended in the backlog's burst: it says so, with no rate or a rate above the clock
        assert "backlog" in text, text
        assert result.summary()["achieved_rate_hz"] is None or result.achieved_rate_hz > CLOCK_HZ
    else:  # the real-time part after the burst
        assert 0.93 * CLOCK_HZ < result.achieved_rate_hz < 1.07 * CLOCK_HZ, result.achieved_rate_hz


def test_a_slow_device_is_named_slow():
    from labrig.acquisition_result import AcquisitionResult

    slow = AcquisitionResult(path="x.h5", n_samples=2048, duration_s=0.5, status="complete", reason="", gaps=[],
                             corrupt_frames=0, overrun_samples=0, achieved_rate_hz=1024.4)
    assert slow.rate_text() == "the device delivered 1024 samples/s, below its 4098 Hz clock"


def test_format_progress_unknowns_are_dashes():
    s = format_progress(0, None, math.nan, math.nan, 0, 0)
    assert "nan" not in s and "ETA —" in s


def test_prepare_message_names_the_first_run_compile():
    assert "first run compiles" in prepare_message(cold=True)
    assert "compiles" not in prepare_message(cold=False)


def test_item_progress_eta():
    t = iter([0.0, 0.0, 2.0, 4.0]).__next__
    out = io.StringIO()
    p = ItemProgress("analysing", 3, True, stream=out, clock=t)
    p("a.h5")
    p("b.h5")
    assert "analysing 2/3: b.h5, ETA 4 s" in out.getvalue()  # 1 took 2 s, 2 to go
    p.close()
    assert "3 session(s) done in 4 s" in out.getvalue()


def test_quiet_silences_progress(monkeypatch):
    from labrig import log

    monkeypatch.setattr(log, "verbosity", -1)
    out = io.StringIO()
    ProgressLine(True, stream=out).stage("preparing")
    assert out.getvalue() == ""


# ------------------------------------------------------------------------------------------- counts
@pytest.fixture(scope="module")
def model_session(tmp_path_factory):
    """The issue's case: a 1 s model session (an impact before the first index pulse: 4 detected, 3 in complete
    revolutions)."""
    from labrig.model_session import simulate_model_session
    from labrig.rig import NOMINAL_CONDITIONS

    path = tmp_path_factory.mktemp("model") / "m.h5"
    lines = []
    simulate_model_session(path, NOMINAL_CONDITIONS, duration_s=1.0, echo=lines.append)
    return path, lines[0]


@pytest.fixture(scope="module")
def analysed(model_session):
    from labrig.analysis.pipeline import analyse_session

    return analyse_session(model_session[0])


def test_one_count_in_text_json_figure_report_and_model_simulate(model_session, analysed, tmp_path):
    from labrig.analysis.impact_counts import impact_counts
    from labrig.analysis.plots import plot_impacts
    from labrig.analysis.report import write_report

    path, model_line = model_session
    a = analysed
    n = impact_counts(a)
    assert n.detected == len(a.impacts) == a.score["n_detected"]
    assert n.in_complete_revolutions == int(a.impacts_per_revolution_counts.sum())
    assert n.detected != n.in_complete_revolutions  # the case that printed "3 impacts ... 4 detected"

    text = runner.invoke(app, ["analyze", "impacts", str(path)]).output
    first = text.splitlines()[0]
    assert f"{n.detected} impacts detected ({n.in_complete_revolutions} in {n.n_revolutions} complete revolutions" in first
    assert f"{n.detected} detected)" in text  # the score line agrees with the first line
    js = json.loads(runner.invoke(app, ["analyze", "impacts", str(path), "--json"]).output)
    assert js["impact_counts"]["detected"] == len(js["impacts"]) == js["score"]["n_detected"] == n.detected
    assert js["impact_counts"]["in_complete_revolutions"] == sum(js["per_revolution_impact_counts"].values())
    summary = "\n".join(a.text_lines())
    assert f"impacts: {n.detected} impacts detected ({n.in_complete_revolutions} in" in summary

    fig = plot_impacts(path, a, tmp_path / "impacts.png")
    title = fig._suptitle.get_text()
    assert f"revolutions 1–3 of {n.n_revolutions}" in title and f"{n.detected} impacts detected" in title
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    shown = int(a.impacts.take((a.impacts.sample >= 0)).t_s.size)
    marked = next(t for t in legend if t.startswith("impacts shown"))
    assert re.fullmatch(rf"impacts shown \((\d+) of {n.detected}\)", marked) and shown == n.detected
    assert any(t.startswith("predicted: impact rule") for t in legend)
    assert any(t == "predicted: clearance model" for t in legend)

    html = write_report([a], tmp_path / "r.html").read_text()
    assert f"<th>impacts detected</th><td>{n.detected}</td>" in html
    assert f"<td>{n.in_complete_revolutions}</td>" in html
    assert f"{a.score['matched']} / {a.score['n_true']} / {n.detected}" in html

    # `model simulate` counts the model's contact events (the truth): labelled as such, equal to the score's n_true
    m = re.search(r"(\d+) model impacts \(contact events", model_line)
    assert m and int(m.group(1)) == a.score["n_true"], model_line


# ------------------------------------------------------------------------------------------- figures
def _overlaps(fig, legend, ax) -> bool:
    fig.canvas.draw()
    lb = legend.get_window_extent()
    ab = ax.get_window_extent()
    return lb.x0 < ab.x1 and lb.x1 > ab.x0 and lb.y0 < ab.y1 and lb.y1 > ab.y0


def test_legends_never_cover_the_plotted_data(model_session, analysed, tmp_path):
    from labrig.analysis.overlay import plot_overlay
    from labrig.analysis.plots import plot_impacts

    path, _ = model_session
    a = analysed
    for fig in (plot_impacts(path, a, tmp_path / "i.png"), plot_overlay(a, path=tmp_path / "o.png")):
        for ax in fig.axes:
            if ax.get_legend() is not None:
                assert not _overlaps(fig, ax.get_legend(), ax), ax.get_ylabel()


def test_overlay_axis_from_measured_data_model_spike_clipped_and_marked(model_session, analysed, tmp_path):
    from labrig.analysis.overlay import overlay_summary, plot_overlay

    path, _ = model_session
    a = analysed
    fig = plot_overlay(a, path=tmp_path / "o.png")
    torque = next(ax for ax in fig.axes if "torque" in ax.get_ylabel())
    lo, hi = torque.get_ylim()
    pr = a.profiles["torque"]
    span = float(np.max(pr["mean"] + pr["std"]) - np.min(pr["mean"] - pr["std"]))
    assert hi - lo < 1.5 * span  # the measured curve fills the axis
    s = overlay_summary(a)
    spike = s["panels"]["torque"]["models"]["clearance model input torque"]
    assert spike["outside_measured_axis"] and spike["min"] < lo
    notes = " ".join(t.get_text() for t in torque.texts)
    assert "clipped" in notes and f"{spike['min']:.3g}" in notes


def test_overlay_json_exists(model_session, tmp_path):
    path, _ = model_session
    r = runner.invoke(app, ["analyze", "overlay", str(path), "--plot", str(tmp_path / "o.png"), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert set(d["panels"]) >= {"accel", "torque"} and d["plot"].endswith("o.png")


def test_strain_plot_has_no_empty_frequency_panel():
    import pandas as pd

    from labrig.analysis.plots import plot_strain_per_revolution

    df = pd.DataFrame({"revolution": [0, 1], "peak_tension_microstrain": [1.0, 2.0],
                       "peak_compression_microstrain": [-1.0, -2.0], "dominant_frequency_Hz": [np.nan, np.nan]})
    assert len(plot_strain_per_revolution(df).axes) == 1
    df["dominant_frequency_Hz"] = [78.0, 79.0]
    assert len(plot_strain_per_revolution(df).axes) == 2


# ------------------------------------------------------------------------------------------- the rest
def test_info_shows_kind_operator_notes_created(model_session):
    path, _ = model_session
    out = runner.invoke(app, ["info", str(path)]).output
    assert "model session" in out and "(simulated)" not in out
    assert re.search(r"created\s+\d{4}-\d\d-\d\dT", out) and "operator" in out and "notes" in out


def test_model_kinematics_names_theta3_with_one_unit():
    js = json.loads(runner.invoke(app, ["model", "kinematics", "--json"]).output)
    header = runner.invoke(app, ["model", "kinematics"]).output.splitlines()[0].split(",")
    for name in ("theta3_deg", "theta4_deg"):
        assert name in js and name in header
    assert not any(k.startswith("theta") and k.endswith("_rad") for k in js)
    row = runner.invoke(app, ["model", "kinematics"]).output.splitlines()[1].split(",")
    assert float(row[header.index("theta3_deg")]) == pytest.approx(js["theta3_deg"][0], rel=1e-6)


def test_compare_keeps_the_path_and_says_why_a_grid_is_missing(model_session, tmp_path):
    path, _ = model_session
    r = runner.invoke(app, ["analyze", "compare", str(path), "--plot", str(tmp_path / "c.png")])
    assert r.exit_code == 0, r.output
    assert str(path) in r.stdout
    assert "couplers figure not drawn: it needs a rigid steel-5mm session" in r.output


def test_compare_gives_duplicate_sessions_distinct_legends(model_session, tmp_path):
    import shutil

    from labrig.analysis.campaign import analyse_campaign, plot_clearance_grid

    path, _ = model_session
    twin = tmp_path / "twin.h5"
    shutil.copy(path, twin)
    fig = plot_clearance_grid(analyse_campaign([path, twin]))
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert len(labels) == 2 and len(set(labels)) == 2, labels


def test_report_shows_session_facts_and_a_readable_campaign_table(model_session, tmp_path):
    import shutil

    from labrig.analysis.report import write_report

    path, _ = model_session
    twin = tmp_path / "twin.h5"
    shutil.copy(path, twin)
    html = write_report([str(path), str(twin)], tmp_path / "r.html").read_text()
    assert "<th>kind</th><td>model session (labrig model simulate)</td>" in html
    assert re.search(r"<th>created \(UTC\)</th><td>\d{4}-\d\d-\d\dT", html)
    assert "<th>operator</th>" in html and "<th>notes</th><td>model session" in html
    campaign = html[html.index("<h2>Campaign</h2>"):html.index("</table>", html.index("<h2>Campaign</h2>"))]
    assert "clearance (mm)" in campaign and "clearance_mm" not in campaign and "impacts / rev" in campaign
    assert "<td>model</td>" in campaign and "twin.h5" in campaign
    for raw in ("True", "False", "None", "{", "nan"):
        assert raw not in re.sub(r"<[^>]+>", " ", html.split("<body>")[1].split("<img")[0]), raw  # no Python reprs


@pytest.mark.slow
def test_acquire_progress_prepares_and_shows_no_nan(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "labrig", "acquire", "--simulate", "--fast", "--samples", "2000",
                        "--progress", "-o", str(tmp_path / "a.h5")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.startswith("preparing the simulated rig"), r.stderr
    assert "nan" not in r.stderr.lower(), r.stderr
    q = subprocess.run([sys.executable, "-m", "labrig", "acquire", "--simulate", "--fast", "--samples", "2000",
                        "--progress", "--quiet", "-o", str(tmp_path / "b.h5")], capture_output=True, text=True, timeout=300)
    assert q.returncode == 0 and "preparing" not in q.stderr, q.stderr


@pytest.mark.slow
def test_replay_report_and_compare_show_progress(model_session, tmp_path):
    import shutil
    import subprocess
    import sys

    path, _ = model_session
    twin = tmp_path / "twin.h5"
    shutil.copy(path, twin)
    from labrig.acquisition import acquire

    recorded = acquire(simulate=True, n_samples=3000, rate="max", output=tmp_path / "rec.h5", handle_signals=False).path
    r = subprocess.run([sys.executable, "-m", "labrig", "replay", str(recorded), "--to", str(tmp_path / "copy.h5"),
                        "--rate", "max", "--progress"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "samples/s" in r.stderr and "ETA" in r.stderr and "nan" not in r.stderr.lower(), r.stderr
    rep = runner.invoke(app, ["report", str(path), str(twin), "-o", str(tmp_path / "r.html"), "--progress"])
    assert rep.exit_code == 0 and "analysing 2/2: " in rep.output and "2 session(s) done" in rep.output, rep.output
    cmp = runner.invoke(app, ["analyze", "compare", str(path), str(twin), "--progress"])
    assert cmp.exit_code == 0 and "analysing 1/2: " in cmp.output, cmp.output
    quiet = runner.invoke(app, ["analyze", "compare", str(path), str(twin), "--no-progress"])
    assert "analysing" not in quiet.output


# ------------------------------------------------------------------------------- --quiet / --verbose
def _leaf_commands() -> list[list[str]]:
    """Every command of the CLI as its path of names (the lazy ones and the sub-apps' included)."""
    import typer

    def walk(group, path, ctx):
        for name in group.list_commands(ctx):
            command = group.get_command(ctx, name)
            if hasattr(command, "list_commands"):  # a group (typer vendors click: no isinstance on click.Group)
                yield from walk(command, [*path, name], command.context_class(command, parent=ctx, info_name=name))
            else:
                yield [*path, name]

    root = typer.main.get_command(app)
    return list(walk(root, [], root.context_class(root, info_name="labrig")))


def test_every_command_takes_quiet_and_verbose_anywhere():
    from labrig import log

    commands = _leaf_commands()
    names = {" ".join(c) for c in commands}
    assert {"acquire", "replay", "reproduce", "import", "report", "demo", "view", "analyze compare",
            "model simulate"} <= names, names
    try:
        for path in commands:  # each spelling, before and after the command's name
            for args, level in (([*path, "-q", "--help"], -1), (["--quiet", *path, "--help"], -1),
                                (["-v", *path, "--help"], 1), ([*path, "--verbose", "--help"], 1)):
                r = runner.invoke(app, args)
                assert r.exit_code == 0 and "Usage:" in r.output, (args, r.output)
                assert log.verbosity == level, args
    finally:
        log.configure(0)


@pytest.mark.parametrize("flags, shown", [([], True), (["-q"], False), (["--quiet"], False)])
def test_quiet_silences_the_progress_of_reproduce(monkeypatch, tmp_path, flags, shown):
    import typer

    import labrig.reproduce
    from labrig import log

    seen = {}

    def fake_reproduce(output, **kw):  # the campaign itself is tests/test_reproduce.py's
        seen.update(kw)
        raise typer.Exit(0)

    monkeypatch.setattr(labrig.reproduce, "reproduce", fake_reproduce)
    try:
        r = runner.invoke(app, [*flags, "reproduce", "--quick", "--output", str(tmp_path / "rep")])
    finally:
        log.configure(0)
    assert r.exit_code == 0, r.output
    assert seen["progress"] is shown


def test_quiet_silences_progress_forced_on_in_report_and_compare(model_session, tmp_path):
    from labrig import log

    path, _ = model_session
    try:
        loud = runner.invoke(app, ["report", str(path), "-o", str(tmp_path / "a.html"), "--progress"])
        quiet = runner.invoke(app, ["report", str(path), "-o", str(tmp_path / "b.html"), "--progress", "-q"])
        cmp = runner.invoke(app, ["--quiet", "analyze", "compare", str(path), "--progress"])
    finally:
        log.configure(0)
    assert loud.exit_code == 0 and "analysing 1/1" in loud.output, loud.output  # the test can see progress
    assert quiet.exit_code == 0 and "analysing" not in quiet.output and "done in" not in quiet.output, quiet.output
    assert cmp.exit_code == 0 and "analysing" not in cmp.output, cmp.output


@pytest.mark.slow
def test_quiet_silences_progress_forced_on_in_replay_to_and_demo(tmp_path):
    import subprocess
    import sys

    from labrig.acquisition import acquire

    recorded = acquire(simulate=True, n_samples=3000, rate="max", output=tmp_path / "rec.h5", handle_signals=False).path
    for args in (["replay", str(recorded), "--to", str(tmp_path / "copy.h5"), "--rate", "max", "--progress", "-q"],
                 ["-q", "demo", "--fast", "--duration", "0.6", "--output-dir", str(tmp_path / "demo"), "--progress"]):
        r = subprocess.run([sys.executable, "-m", "labrig", *args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert "samples/s" not in r.stderr and "preparing" not in r.stderr and "ETA" not in r.stderr, (args, r.stderr)
