"""labrig reproduce: the thesis' campaign through the simulated devices, against the model and the thesis."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from labrig.errors import UsageError
from labrig.rig import IDENTIFIED_RIG, Conditions

ROOT = Path(__file__).resolve().parents[1]
TINY = (Conditions(speed_rpm=277.0, clearance_mm=1.0, coupler="steel-5mm"),
        Conditions(speed_rpm=277.0, clearance_mm=0.0, coupler="steel-5mm"))


def test_verdict_on_hand_made_points():
    from labrig.reproduce import verdict

    assert [verdict(v, 100.0) for v in (70.0, 100.0, 130.0)] == ["within"] * 3
    assert [verdict(v, 100.0) for v in (69.9, 130.1, 1e6, 0.0)] == ["outside"] * 4
    assert verdict(math.nan, 100.0) == verdict(None, 100.0) == verdict(math.inf, 100.0) == "not reached"
    assert verdict(1400.0, 2000.0, "at_least") == "within" and verdict(1e5, 2000.0, "at_least") == "within"
    assert verdict(1399.0, 2000.0, "at_least") == "outside"
    assert verdict(120.0, 100.0, tolerance=0.1) == "outside"
    with pytest.raises(UsageError):
        verdict(1.0, 1.0, "about")


def _run(coupler, cl, rpm, model, session):
    return {"conditions": {"coupler": coupler, "clearance_mm": cl, "speed_rpm": rpm},
            "model": {"peak_accel_m_s2": model, "peak_strain_microstrain": model},
            "session": {"peak_accel_m_s2": session, "peak_strain_microstrain": None}}


def test_thesis_points_on_hand_made_runs():
    from labrig.reproduce import thesis_points

    rows = thesis_points([_run("steel-5mm", 1.0, 415.0, 1250.0, 1400.0), _run("aluminium-4mm", 0.0, 277.0, 80.0, 50.0),
                          _run("steel-2mm", 0.5, 277.0, 1.0, 1.0)])   # no thesis number at steel-2mm 0.5 mm
    by = {(r["quantity"], r["coupler"]): r for r in rows}
    assert len(rows) == 2   # the steel-5mm 1 mm 415 rpm acceleration, the aluminium-4mm 277 rpm strain
    a = by["accel", "steel-5mm"]
    assert a["thesis"] == 1000.0 and a["model_ratio"] == pytest.approx(1.25) and a["model_verdict"] == "within"
    assert a["session_ratio"] == pytest.approx(1.4) and a["session_verdict"] == "outside"
    assert "simulated devices" in a["why"]
    s = by["strain", "aluminium-4mm"]
    assert s["thesis"] == 50.0 and s["model_verdict"] == "outside" and s["session_verdict"] == "not reached"
    assert "bridge gain" in s["why"] and "no value" in s["why"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from labrig.reproduce import reproduce

    out = tmp_path_factory.mktemp("repro") / "out"
    t0 = time.perf_counter()
    rep = reproduce(out, conditions=TINY, duration_s=1.0, workers=1)
    return rep, time.perf_counter() - t0


def test_tiny_reproduction_matches_the_model_called_directly(tiny):
    from labrig.analysis.model.response import daq_view, identified_cycle, in_rotation_sense
    from labrig.session import open_session

    rep, _ = tiny
    pts = {(p["clearance_mm"], p["quantity"]): p for p in rep.points}
    assert set(pts) == {(1.0, "accel"), (0.0, "accel")}
    # the model's value: the identified rig run here, independently of labrig.reproduce
    cyc = identified_cycle(277.0, 1.0, "steel-5mm")
    # as a device records it: forward in time, through a causal (minimum-phase) chain
    direct = np.abs(daq_view(in_rotation_sense(cyc).follower_accel_m_s2, 277.0, bandwidth_hz=IDENTIFIED_RIG["bandwidth_hz"],
                             phase="minimum")).max()
    assert pts[1.0, "accel"]["model"] == pytest.approx(direct, rel=1e-9)
    assert pts[0.0, "accel"]["model"] == pytest.approx(np.abs(identified_cycle(277.0, 0.0, "steel-5mm")
                                                              .follower_accel_m_s2).max(), rel=1e-9)
    assert pts[1.0, "accel"]["model_ratio"] == pytest.approx(direct / 400.0)
    # the session's value: a real session file from sim://, its raw samples read back here
    for run in rep.runs:
        with open_session(run["path"]) as s:
            assert float(s.conditions["speed_rpm"]) == run["conditions"]["speed_rpm"]
            raw = np.abs(s.read("accel")["accel"]).max()
        assert 0.7 * raw <= run["session"]["peak_accel_m_s2"] <= raw
    # the report's files, and the same numbers in each
    for f in ("report.html", "report.json", "thesis_points.csv", "model-vs-thesis.md", "ratios.png", "ma_rule.png",
              "spring.png"):
        assert (rep.output_dir / f).stat().st_size > 0, f
    js = json.loads((rep.output_dir / "report.json").read_text())
    csv = pd.read_csv(rep.output_dir / "thesis_points.csv")
    assert csv["model"].tolist() == pytest.approx([p["model"] for p in js["points"]])
    assert "400" in (rep.output_dir / "model-vs-thesis.md").read_text()
    # M_A rule rows for the condition with clearance; the spring remedy at the run's speed
    assert [r["clearance_mm"] for r in rep.ma_rule] == [1.0] and rep.ma_rule[0]["ma_sign_changes_deg"]
    # each impact cluster's angle and size against the rule and the thesis' "two impacts per revolution"
    row, run = rep.ma_rule[0], next(r for r in rep.runs if r["conditions"]["clearance_mm"] == 1.0)
    assert len(row["model_impact_peak_force_N"]) == len(row["model_impacts_deg"]) == run["model"]["impacts_per_revolution"]
    assert all(f > 0 for f in row["model_impact_peak_force_N"])
    assert [c["angle_deg"] for c in row["detected_clusters"]] == pytest.approx(row["detected_clusters_deg"])
    assert all(c["size_median_m_s2"] > 0 and 0 < c["per_revolution"] for c in row["detected_clusters"])
    assert row["two_impacts"].startswith(("identified rig agrees", "identified rig differs"))
    assert f"{len(row['ma_sign_changes_deg'])} sign" in row["two_impacts"] and "(identified device)" in row["two_impacts"]
    assert run["session"]["device_model"] == "identified"  # the sessions play the model column's rig
    assert "thesis: two impacts per revolution" in (rep.output_dir / "report.html").read_text()
    opt = {r["spring"]: r for r in rep.spring}
    assert opt["optimum"]["ideal_joint_ma_sign_changes"] == 0 < opt["none"]["ideal_joint_ma_sign_changes"]
    assert opt["optimum"]["peak_accel_m_s2"] < opt["none"]["peak_accel_m_s2"]


def test_tiny_reproduction_is_fast(tiny):
    assert tiny[1] < 10.0


def test_second_run_hits_the_cache_and_needs_force(tiny):
    from labrig.reproduce import reproduce

    rep, _ = tiny
    assert rep.computed == 2 and rep.cached == 0
    with pytest.raises(UsageError, match="already holds a report"):
        reproduce(rep.output_dir, conditions=TINY, duration_s=1.0, workers=1)
    mtimes = [os.stat(r["path"]).st_mtime_ns for r in rep.runs]
    (rep.output_dir / "report.html").write_text("stale")
    t0 = time.perf_counter()
    again = reproduce(rep.output_dir, conditions=TINY, duration_s=1.0, workers=1, force=True)
    assert time.perf_counter() - t0 < 3.0
    assert again.computed == 0 and again.cached == 2
    assert [os.stat(r["path"]).st_mtime_ns for r in again.runs] == mtimes   # sessions not re-recorded
    assert again.points == rep.points
    assert "labrig reproduce" in (rep.output_dir / "report.html").read_text()  # overwritten


def test_cache_key_holds_the_code_version(monkeypatch):
    import labrig.reproduce as r

    k = r.cache_key("condition", [277.0, 1.0, "steel-5mm", 1.0, 1])
    monkeypatch.setattr(r, "code_version", lambda: "other")
    assert r.cache_key("condition", [277.0, 1.0, "steel-5mm", 1.0, 1]) != k


@pytest.mark.parametrize("kind", ["file", "under-file"])
def test_bad_output_is_one_line_and_exit_2(tmp_path, kind):
    from labrig.cli import app

    f = tmp_path / "taken"
    f.write_text("x")
    target = f if kind == "file" else f / "sub"
    res = CliRunner().invoke(app, ["reproduce", "--quick", "--output", str(target)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--output" in lines[0], res.output
    assert f.read_text() == "x"


def test_bad_workers_is_refused_before_any_work(tmp_path):
    from labrig.cli import app

    res = CliRunner().invoke(app, ["reproduce", "--quick", "--workers", "0", "--output", str(tmp_path / "r")])
    assert res.exit_code == 2 and "--workers" in res.output, res.output
    assert not (tmp_path / "r").exists()


def test_quick_set_is_the_documented_subset():
    from labrig.reproduce import QUICK_CONDITIONS, THESIS_FIGURES

    assert {c.coupler for c in QUICK_CONDITIONS} == {"steel-5mm", "steel-1.5mm"}
    assert {c.clearance_mm for c in QUICK_CONDITIONS} == {0.0, 1.0} and len(QUICK_CONDITIONS) == 12
    # every acceleration number the thesis gives, the identification's 14 points included
    assert sum(p.quantity == "accel" for p in THESIS_FIGURES) == 15


@pytest.mark.slow
def test_quick_run_in_two_minutes_and_docs_table_is_generated(tmp_path):
    # the whole --quick set as a subprocess on this machine's cores; docs/model.md's block is its table
    from labrig.reproduce_report import docs_block

    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "labrig", "reproduce", "--quick", "--quiet", "--output",
                          str(tmp_path / "q")], capture_output=True, text=True, timeout=300)
    elapsed = time.perf_counter() - t0
    assert res.returncode == 0, res.stderr
    assert elapsed < 120.0
    assert (tmp_path / "q" / "model-vs-thesis.md").read_text() == docs_block(ROOT / "docs" / "model.md")


def test_campaign_sample_data_is_a_subset_of_reproduce_sessions():
    from labrig.acquisition import samples_of_duration
    from labrig.reproduce import FULL_CONDITIONS, FULL_DURATION_S, session_name
    from labrig.session import open_session

    files = sorted((ROOT / "sample_data" / "campaign").glob("*.h5"))
    assert len(files) == 17 and sum(f.stat().st_size for f in files) <= 20 * 2**20
    names = {session_name(c): c for c in FULL_CONDITIONS}
    for f in files:
        c = names[f.stem]                       # named as labrig reproduce names its sessions
        with open_session(f) as s:
            assert s.status == "complete" and s.truth is not None and s.n_samples == samples_of_duration(FULL_DURATION_S)
            assert {k: s.conditions[k] for k in ("speed_rpm", "clearance_mm", "coupler")} == \
                {"speed_rpm": c.speed_rpm, "clearance_mm": c.clearance_mm, "coupler": c.coupler}
    assert {names[f.stem].coupler for f in files} == {c.coupler for c in FULL_CONDITIONS}


def test_the_m_a_table_puts_a_clockwise_device_s_clusters_on_the_thesis_angle():
    """A session whose device plays the clockwise identified rig gives its clusters on psi = 360° - theta; the
    M_A table (rule and model on theta) converts them, so the offsets compare like with like."""
    from labrig.reproduce import ma_rule_rows

    def run(device_model):
        return {"conditions": {"coupler": "steel-5mm", "clearance_mm": 1.0, "speed_rpm": 277.0},
                "model": {"ma_sign_changes_deg": [53.0, 332.0], "impact_angles_deg": [340.0],
                          "impact_peak_force_N": [100.0]},
                "session": {"cluster_angles_deg": [15.0], "impact_rule_deg": [],
                            "clusters": [{"angle_deg": 15.0, "per_revolution": 1.0, "size_median_m_s2": 50.0,
                                          "peak_mean_m_s2": 80.0}], "device_model": device_model}}

    cw, ccw = ma_rule_rows([run("identified"), run("pre-identification")])
    assert cw["detected_clusters_deg"] == [345.0] and cw["detected_clusters"][0]["angle_deg"] == 345.0
    assert cw["detected_offsets_deg"] == [pytest.approx(13.0)]
    assert ccw["detected_clusters_deg"] == [15.0] and ccw["detected_offsets_deg"] == [pytest.approx(-38.0)]
    assert "(identified device)" in cw["two_impacts"] and "(pre-identification device)" in ccw["two_impacts"]
