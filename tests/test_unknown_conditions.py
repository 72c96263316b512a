"""Conditions from measurements (issue 11 item 3): unknown instead of invented, measured speed, `labrig annotate`.

The recording: a 415 rpm / 0.5 mm / aluminium-4mm session played back through ``--port replay://...``. A looped
replay does not claim to be the simulation (labrig.replay), so to acquisition it is a device like any real one.
"""
from __future__ import annotations

import hashlib
import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from labrig.acquisition import acquire
from labrig.analysis.pipeline import analyse_session
from labrig.cli import app
from labrig.replay import replay_url
from labrig.rig import Conditions
from labrig.session import open_session

runner = CliRunner()
N = 24_600  # 6 s: 41 revolutions at 415 rpm


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    path = tmp_path_factory.mktemp("unknown") / "original.h5"
    acquire(simulate=True, rate="max", n_samples=N, output=path, speed_rpm=415, clearance_mm=0.5,
            coupler="aluminium-4mm", handle_signals=False)
    return path


def _raw_digest(path) -> str:
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        for group in ("channels", "events"):
            for name in sorted(f[group]):
                h.update(name.encode() + f[group][name][()].tobytes())
        h.update(f["gaps"][()].tobytes() if "gaps" in f else b"")
    return h.hexdigest()


@pytest.fixture(scope="module")
def copy(original, tmp_path_factory):
    out = tmp_path_factory.mktemp("unknown") / "copy.h5"
    url = replay_url(original, rate="max", loop=True)
    result = runner.invoke(app, ["acquire", "--port", url, "--samples", str(N), "-o", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    return out, result.stderr


def test_a_real_port_without_conditions_records_them_as_unknown_with_one_warning(copy):
    out, stderr = copy
    warnings = [line for line in stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "recorded as unknown" in warnings[0] and "speed_rpm" in warnings[0]
    with open_session(out) as s:
        assert s.conditions == {"speed_rpm": None, "clearance_mm": None, "coupler": None}
        assert Conditions.from_record(s.conditions, where=str(out)) == Conditions.unknown()
        assert s.rig["nominal_speed_rpm"] is None and s.rig["coupler_assumed_for_masses"] == "steel-5mm"
    with h5py.File(out, "r") as f:  # unknown: JSON null, and no flat attribute that a reader could take as a value
        assert json.loads(f.attrs["conditions"])["speed_rpm"] is None and "speed_rpm" not in f.attrs
    info = runner.invoke(app, ["info", str(out)])
    assert info.exit_code == 0 and "unknown rpm, clearance unknown mm, coupler unknown" in info.stdout


def test_the_analysis_uses_the_measured_speed_and_finds_the_impacts_of_the_original(original, copy):
    out, _ = copy
    a0, a1 = analyse_session(original), analyse_session(out)
    ipr0 = a0.impact_summary["impacts_per_revolution"]
    ipr1 = a1.impact_summary["impacts_per_revolution"]
    assert ipr0 > 0.5 and abs(ipr1 - ipr0) <= 0.05 * ipr0, (ipr0, ipr1)
    assert a1.crank["model_speed_source"] == "index pulses"
    assert a1.crank["model_speed_rpm"] == pytest.approx(415, rel=0.01)
    assert len(a1.warnings) == 1 and "no recorded crank speed" in a1.warnings[0] and "measured" in a1.warnings[0]
    assert a0.warnings == [] and a0.crank["model_speed_rpm"] == pytest.approx(415, rel=0.01)
    assert any("measured crank speed" in n for n in a1.predictions["notes"])
    cli = runner.invoke(app, ["analyze", "impacts", str(out)])
    assert cli.exit_code == 0 and cli.stderr.count("warning:") == 1 and "measured" in cli.stderr


def test_annotate_corrects_the_conditions_and_keeps_the_raw_data(copy, tmp_path):
    out, _ = copy
    target = tmp_path / "annotated.h5"
    target.write_bytes(out.read_bytes())
    before = _raw_digest(target)
    r = runner.invoke(app, ["annotate", str(target), "--speed", "415", "--clearance", "0.5", "--coupler",
                            "aluminium-4mm", "--operator", "Ada", "--notes", "conditions from the lab book"])
    assert r.exit_code == 0, r.output
    assert "speed_rpm unknown -> 415.0" in r.stdout
    assert _raw_digest(target) == before
    with open_session(target) as s:
        assert s.conditions == {"speed_rpm": 415.0, "clearance_mm": 0.5, "coupler": "aluminium-4mm"}
        assert s.operator == "Ada" and s.notes == "conditions from the lab book"
        assert s.rig["nominal_speed_rpm"] == 415.0 and s.rig["coupler"] == "aluminium-4mm"
    with h5py.File(target, "r") as f:
        history = json.loads(f.attrs["annotations"])
        assert f.attrs["speed_rpm"] == 415.0
    assert len(history) == 1 and history[0]["changes"]["speed_rpm"] == [None, 415.0]
    assert history[0]["time_utc"].endswith("Z") or "+" in history[0]["time_utc"]
    assert analyse_session(target).warnings == []
    # a wrong nominal speed: the analysis still uses the measured one, and says they differ
    r = runner.invoke(app, ["annotate", str(target), "--speed", "277"])
    assert r.exit_code == 0, r.output
    a = analyse_session(target)
    assert len(a.warnings) == 1 and "differs from the measured" in a.warnings[0]
    assert a.crank["model_speed_rpm"] == pytest.approx(415, rel=0.01)
    with h5py.File(target, "r") as f:
        assert len(json.loads(f.attrs["annotations"])) == 2
    assert _raw_digest(target) == before


def test_annotate_refuses_bad_values_and_live_sessions(copy, tmp_path):
    out, _ = copy
    target = tmp_path / "a.h5"
    target.write_bytes(out.read_bytes())
    r = runner.invoke(app, ["annotate", str(target), "--speed", "fast"])
    assert r.exit_code == 2 and r.stderr.strip() == \
        "labrig: error: --speed: speed must be a crank speed in rpm between 0 and 2000, got 'fast'"
    r = runner.invoke(app, ["annotate", str(target)])
    assert r.exit_code == 2 and "nothing to change" in r.stderr
    (tmp_path / "a.h5.journal").write_bytes(b"")
    r = runner.invoke(app, ["annotate", str(target), "--speed", "415"])
    assert r.exit_code == 2 and "a.h5.journal" in r.stderr
    with open_session(target) as s:
        assert s.conditions["speed_rpm"] is None


def test_a_replayed_simulation_records_the_conditions_it_plays(original, tmp_path):
    """Not looped, a replay of a simulated session is that simulation: its conditions are known, no warning."""
    out = tmp_path / "sim-copy.h5"
    result = acquire(replay_url(original, rate="max"), n_samples=4096, output=out, handle_signals=False)
    assert result.warnings == []
    with open_session(out) as s:
        assert s.conditions == {"speed_rpm": 415.0, "clearance_mm": 0.5, "coupler": "aluminium-4mm"}
        np.testing.assert_array_equal(s.read("accel", 0, 4096)["accel"],
                                      open_session(original).read("accel", 0, 4096)["accel"])
