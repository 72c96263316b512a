"""``labrig analyze ...`` and ``labrig report`` (labrig/cli_analyze.py) through typer's CliRunner.

The sub-app is mounted on a throwaway Typer app here (labrig/cli.py mounts it for real); sessions are real
simulated recordings.
"""
from __future__ import annotations

import json

import pytest
import typer
from matplotlib.image import imread
from typer.testing import CliRunner

from labrig.acquisition import acquire
from labrig.cli_analyze import analyze_app, report_command
from labrig.errors import AnalysisError, SessionFormatError, UsageError

FS = 1 / 0.000244


@pytest.fixture(scope="module")
def app():
    a = typer.Typer()
    a.add_typer(analyze_app, name="analyze")
    a.command("report")(report_command)
    return a


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_analyze")
    out = {}
    for key, (speed, clearance, coupler) in {"a": (415, 1.0, "steel-5mm"), "b": (415, 0.5, "steel-5mm"),
                                             "c": (415, 1.0, "aluminium-3mm")}.items():
        out[key] = d / f"{key}.h5"
        acquire(simulate=True, rate="max", n_samples=int(4 * FS), speed_rpm=speed, clearance_mm=clearance,
                coupler=coupler, output=out[key])
    out["dir"] = d
    return out


def run(app, *args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _png_ok(path, min_w=600, min_h=300):
    assert path.exists() and path.stat().st_size > 10_000
    img = imread(path)
    assert min_h <= img.shape[0] <= 3000 and min_w <= img.shape[1] <= 3000
    assert img.std() > 0.05


def test_impacts_json_keys(app, files):
    res = run(app, "analyze", "impacts", files["a"], "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    for key in ("impacts", "impacts_per_revolution", "predicted_impact_angles_deg", "score"):
        assert key in d
    assert d["impacts"] and set(d["impacts"][0]) >= {"t_s", "revolution", "crank_angle_deg", "peak_m_s2"}
    assert set(d["score"]) >= {"precision", "recall"} and 0 <= d["score"]["recall"] <= 1
    assert len(d["predicted_impact_angles_deg"]) >= 2


def test_impacts_text_prints_scores_and_plot(app, files, tmp_path):
    plot = tmp_path / "imp.png"
    res = run(app, "analyze", "impacts", files["a"], "--plot", plot)
    assert res.exit_code == 0, res.output
    assert "precision" in res.output and "recall" in res.output and "per revolution" in res.output
    _png_ok(plot)


def test_strain_json_and_svg_plot(app, files, tmp_path):
    plot = tmp_path / "strain.svg"
    res = run(app, "analyze", "strain", files["a"], "--json", "--plot", plot)
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["peak_tension_microstrain"] > 0 > d["peak_compression_microstrain"]
    assert d["bridge"]["type"] == "half-bending"
    for k in ("gain", "excitation_V", "gauge_factor", "gauge_resistance_ohm", "lead_resistance_ohm", "zero_V"):
        assert k in d["bridge"]
    svg = plot.read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg and "coupler strain" in svg


def test_overlay_png(app, files, tmp_path):
    plot = tmp_path / "ov.png"
    res = run(app, "analyze", "overlay", files["a"], "--plot", plot)
    assert res.exit_code == 0, res.output
    _png_ok(plot, min_w=900, min_h=700)


def test_compare_csv_and_grids(app, files, tmp_path):
    csv = tmp_path / "c.csv"
    plot = tmp_path / "cmp.png"
    res = run(app, "analyze", "compare", files["dir"], "--csv", csv, "--plot", plot)
    assert res.exit_code == 0, res.output
    import pandas as pd

    df = pd.read_csv(csv)
    assert len(df) == 3 and {"coupler", "clearance_mm", "speed_rpm", "peak_accel_m_s2", "impacts_per_revolution",
                             "peak_strain_microstrain", "peak_torque_Nm"} <= set(df.columns)
    _png_ok(tmp_path / "cmp-clearances.png")
    _png_ok(tmp_path / "cmp-couplers.png")  # rigid vs aluminium-3mm at 1 mm, 415 rpm
    _png_ok(tmp_path / "cmp-strain.png")


def test_report_html(app, files, tmp_path):
    out = tmp_path / "r.html"
    res = run(app, "report", files["a"], files["c"], "--output", out)
    assert res.exit_code == 0, res.output
    html = out.read_text()
    assert html.startswith("<!DOCTYPE html>") and html.count("data:image/png;base64,") >= 3
    assert "Campaign" in html and "Data quality" in html and "precision" in html


@pytest.mark.parametrize("args,exc", [
    (("analyze", "impacts", "{missing}"), SessionFormatError),
    (("analyze", "overlay", "{a}", "--plot", "x.gif"), UsageError),
    (("report", "{a}", "--output", "r.pdf"), UsageError),
    (("analyze", "compare", "{dir}/nothing*.h5"), UsageError),
])
def test_errors_are_labrig_errors(app, files, tmp_path, args, exc):
    fill = {"missing": tmp_path / "missing.h5", "a": files["a"], "dir": files["dir"]}
    res = run(app, *[a.format(**fill) for a in args])
    assert res.exit_code != 0 and isinstance(res.exception, exc), (res.exception, res.output)
    assert "\n" not in str(res.exception)


def test_strain_without_strain_channel_is_analysis_error(app, tmp_path, files):
    import numpy as np

    from labrig.session import SessionWriter, open_session

    with open_session(files["a"]) as s:
        specs = [c for c in s.channels.values() if c.name in ("accel", "tach")]
        raw = np.column_stack([s.read(c.name, raw=True)[c.name] for c in specs])
        ev = s.events("crank_index")
        cond = s.conditions
    p = tmp_path / "nostrain.h5"
    with SessionWriter(p, specs, conditions=cond, journal=False) as w:
        w.append(0, raw)
        w.add_events("crank_index", ev)
    res = run(app, "analyze", "strain", p)
    assert isinstance(res.exception, AnalysisError)
