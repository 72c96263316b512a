"""The CLI contract: through typer's CliRunner and as a real subprocess."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from labrig.cli import app

runner = CliRunner()
INFO_KEYS = {"format", "format_version", "status", "sample_period_s", "n_samples", "duration_s", "channels",
             "gaps", "conditions", "simulated"}


def _run(*args: str):
    return runner.invoke(app, list(args))


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "s.h5"
    result = _run("acquire", "--simulate", "--samples", "4098", "--fast", "--output", str(out), "--no-progress")
    assert result.exit_code == 0, result.output
    return out


def test_acquire_then_info_json(session):
    result = _run("info", str(session), "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert INFO_KEYS <= set(data)
    assert data["n_samples"] == 4098 and data["sample_period_s"] == 0.000244
    assert data["channels"]["accel"]["units"] == "m/s^2"
    assert data["conditions"] == {"speed_rpm": 277.0, "clearance_mm": 1.0, "coupler": "steel-5mm"}
    assert data["simulated"] is True and data["gaps"] == []


def test_info_text(session):
    result = _run("info", str(session))
    assert result.exit_code == 0 and "277" in result.stdout and "accel [m/s^2]" in result.stdout


@pytest.mark.parametrize("args, needle", [
    (["acquire", "--coupler", "wood"], "unknown coupler 'wood'"),
    (["acquire", "--speed", "-5"], "speed must be"),
    (["acquire", "--clearance", "7"], "clearance must be"),
    (["acquire", "--duration", "1", "--samples", "10"], "not both"),
    (["acquire", "--bogus"], "No such option"),
    (["acquire", "--speed", "fast"], "--speed"),
    (["info", "/nonexistent/file.h5"], "/nonexistent/file.h5"),
    (["acquire", "--port", "/dev/does-not-exist", "--duration", "0.1"], "cannot open port"),
])
def test_bad_input_is_one_line_and_exit_2(args, needle, tmp_path):
    result = _run(*args)
    expected = 1 if "--port" in args else 2
    assert result.exit_code == expected, result.output
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("labrig: error:") and needle in lines[0]
    assert "Traceback" not in result.output


def test_bad_config_is_exit_2(tmp_path):
    bad = tmp_path / "rig.toml"
    bad.write_text("[rig]\nspeed_rpm = 277\ncolour = 'red'\n")
    result = _run("acquire", "--config", str(bad))
    assert result.exit_code == 2 and "unknown key(s) ['colour']" in result.stderr
    bad.write_text("[rig\n")
    result = _run("acquire", "--config", str(bad))
    assert result.exit_code == 2 and "not valid TOML" in result.stderr
    bad.write_text("[calibration.accel]\nsensitivity_V_per_gee = 0.01\n")
    result = _run("acquire", "--config", str(bad), "--samples", "100", "--fast", "-o", str(tmp_path / "x.h5"))
    assert result.exit_code == 2 and "sensitivity_V_per_gee" in result.stderr


def test_config_calibration_is_stored(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[rig]\nspeed_rpm = 415\n[calibration.accel]\nsensitivity_V_per_g = 0.02\n[session]\noperator = 'Ada'\n")
    out = tmp_path / "c.h5"
    result = _run("acquire", "--config", str(cfg), "--samples", "512", "--fast", "-o", str(out), "--no-progress")
    assert result.exit_code == 0, result.output
    from labrig.session import open_session

    with open_session(out) as s:
        assert s.operator == "Ada" and s.conditions["speed_rpm"] == 415
        assert s.channels["accel"].calibration["sensitivity_V_per_g"] == 0.02
        assert s.channels["accel"].scale == pytest.approx(9.80665 / 0.02 * 20 / 65536)


def test_ports_lists_the_simulator():
    result = _run("ports", "--json")
    assert result.exit_code == 0
    assert json.loads(result.stdout)["simulator"]["port"].startswith("sim://")


def test_debug_shows_traceback():
    result = _run("--debug", "acquire", "--coupler", "wood")
    assert result.exit_code == 2 and "Traceback" in result.output + (result.stderr or "")


def test_as_subprocess_exit_codes(tmp_path):
    ok = subprocess.run([sys.executable, "-m", "labrig", "--version"], capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout.startswith("labrig ")
    bad = subprocess.run([sys.executable, "-m", "labrig", "info", str(tmp_path / "missing.h5")], capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.ci_step  # 5-11 s of subprocesses: CI runs it as a step of its own (.ci/run)
def test_info_on_a_live_session(tmp_path):
    """`labrig info` reads a session while another process records it (SWMR)."""
    import time

    out = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, "-m", "labrig", "acquire", "--simulate", "--duration", "8", "-o", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 20
        while not Path(str(out) + ".journal").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        def live_info() -> dict:
            r = subprocess.run([sys.executable, "-m", "labrig", "info", str(out), "--json"], capture_output=True, text=True)
            assert r.returncode == 0, r.stderr
            data = json.loads(r.stdout)
            assert data["status"] == "recording"
            return data

        first = live_info()
        while first["n_samples"] == 0 and time.monotonic() < deadline:  # the first HDF5 flush may take a moment
            first = live_info()
        from labrig.acquisition import FLUSH_INTERVAL_S

        time.sleep(FLUSH_INTERVAL_S + 0.4)  # a live reader sees what the writer flushed (at least once a second)
        second = live_info()
        assert second["n_samples"] > first["n_samples"] > 0
    finally:
        proc.wait(timeout=30)
    r = subprocess.run([sys.executable, "-m", "labrig", "info", str(out), "--json"], capture_output=True, text=True)
    assert json.loads(r.stdout)["status"] == "complete"


def test_simulate_device_says_how_to_connect(tmp_path):
    """The tty path alone on stdout (scripts read it), and on stderr the command that records from it."""
    r = subprocess.run([sys.executable, "-m", "labrig", "simulate-device", "--duration", "0.5"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    tty = r.stdout.splitlines()[0]
    assert tty.startswith("/dev/pts/")
    assert f"labrig acquire --port {tty}" in r.stderr
