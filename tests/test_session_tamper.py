"""Tampered session files (real h5py edits of a real recording): every attribute and table the reader uses
is checked on open, and info, export and the analysis refuse the file with one line naming the problem,
exit 2, never a traceback (issue 9 #10, session part)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from labrig.cli import app
from labrig.errors import SessionFormatError
from labrig.session import open_session


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tamper") / "good.h5"
    proc = subprocess.run([sys.executable, "-m", "labrig", "acquire", "--simulate", "--fast", "--duration", "2",
                           "--output", str(out), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with open_session(out) as s:
        assert s.status == "complete" and s.n_samples > 0 and len(s.events()) > 2
    return out


def _regaps(f: h5py.File, data: np.ndarray) -> None:
    del f["gaps"]
    f.create_dataset("gaps", data=data)


def _reevents(f: h5py.File, data: np.ndarray) -> None:
    del f["events/crank_index"]
    f["events"].create_dataset("crank_index", data=data)


def _shorten(f: h5py.File, names: list[str] | None, n: int) -> None:
    for name in names or json.loads(f["channels"].attrs["order"]):
        f["channels"][name].resize((n,))
    if names is None:
        f["channels/time"].resize((n,))


def _v1_names(ds: h5py.Dataset) -> None:
    """A version-1 channel (``scale``/``offset``) left in a version-2 file."""
    ds.attrs["scale"], ds.attrs["offset"] = ds.attrs["scale_factor"], ds.attrs["add_offset"]
    del ds.attrs["scale_factor"], ds.attrs["add_offset"]


def _retime(f: h5py.File, values: np.ndarray, scale: bool = True) -> None:
    """Replace /channels/time by ``values`` with the same attributes (a dimension scale again if ``scale``)."""
    attrs = {k: v for k, v in f["channels/time"].attrs.items() if k not in ("CLASS", "NAME", "REFERENCE_LIST")}
    for name in json.loads(f["channels"].attrs["order"]):
        f["channels"][name].dims[0].detach_scale(f["channels/time"])
    del f["channels/time"]
    t = f["channels"].create_dataset("time", data=values)
    t.attrs.update(attrs)
    if scale:
        t.make_scale("time")
        for name in json.loads(f["channels"].attrs["order"]):
            f["channels"][name].dims[0].attach_scale(t)


TAMPERS = {
    "1-D gaps": (lambda f: _regaps(f, np.arange(4, dtype=np.int64)), "/gaps must be (k, 2)"),
    "gaps of 3 columns": (lambda f: _regaps(f, np.zeros((2, 3), np.int64)), "/gaps must be (k, 2)"),
    "gap past the end": (lambda f: _regaps(f, np.array([[10, 10**9]], np.int64)), "/gaps reaches sample"),
    "sample_period_ns 0": (lambda f: f.attrs.__setitem__("sample_period_ns", np.int64(0)), "sample_period_ns"),
    "sample_period_ns negative": (lambda f: f.attrs.__setitem__("sample_period_ns", np.int64(-244000)),
                                  "sample_period_ns"),
    "sample_period_ns not an integer": (lambda f: f.attrs.__setitem__("sample_period_ns", 244000.5),
                                        "sample_period_ns must be a positive integer"),
    "speed_rpm fast (flat)": (lambda f: f.attrs.__setitem__("speed_rpm", "fast"), "speed_rpm"),
    "speed_rpm fast (JSON)": (lambda f: (f.attrs.__setitem__("conditions", json.dumps({"speed_rpm": "fast"})),
                                         f.attrs.__delitem__("speed_rpm")), "speed must be a crank speed"),
    "clearance out of range": (lambda f: (f.attrs.__setitem__("conditions", json.dumps({"clearance_mm": 7.0})),
                                          f.attrs.__delitem__("clearance_mm")), "clearance must be"),
    "conditions not JSON": (lambda f: f.attrs.__setitem__("conditions", "{speed: 277"), "'conditions' is not valid JSON"),
    "zero-length channels": (lambda f: _shorten(f, None, 0), "channels hold 0 samples but n_samples says"),
    "unequal channels": (lambda f: _shorten(f, ["accel"], 100), "channels of unequal length"),
    "bad /devices JSON": (lambda f: f["devices"].attrs.__setitem__("stream0", "{not json"),
                          "/devices attribute 'stream0' is not valid JSON"),
    "/devices not an object": (lambda f: f["devices"].attrs.__setitem__("stream0", "[1, 2]"),
                               "/devices attribute 'stream0' must be a JSON object"),
    "events not monotonic": (lambda f: _reevents(f, f["events/crank_index"][()][::-1].copy()),
                             "/events/crank_index is not in increasing order"),
    "events out of range": (lambda f: _reevents(f, np.append(f["events/crank_index"][()], 10**9)),
                            "/events/crank_index holds sample indices outside"),
    "missing scale_factor": (lambda f: f["channels/accel"].attrs.__delitem__("scale_factor"),
                             "has no attribute 'scale_factor'"),
    "version 1 names in a version 2 file": (lambda f: _v1_names(f["channels/current"]), "has no attribute 'scale_factor'"),
    "missing units": (lambda f: f["channels/tach"].attrs.__delitem__("units"), "has no attribute 'units'"),
    "scale_factor nan": (lambda f: f["channels/accel"].attrs.__setitem__("scale_factor", np.nan),
                         "'scale_factor' must be a finite"),
    "add_offset text": (lambda f: f["channels/accel"].attrs.__setitem__("add_offset", "0"), "'add_offset' must be a finite"),
    "no time scale": (lambda f: f["channels"].__delitem__("time"), "/channels/time is missing"),
    "time not a dimension scale": (lambda f: _retime(f, f["channels/time"][()], scale=False), "is not a dimension scale"),
    "time in float seconds": (lambda f: _retime(f, f["channels/time"][()] * 0.000244), "must be 1-D integer sample"),
    "time scale_factor not the period": (lambda f: f["channels/time"].attrs.__setitem__("scale_factor", 0.001),
                                         "'scale_factor' must be the sample period 0.000244 s"),
    "time add_offset": (lambda f: f["channels/time"].attrs.__setitem__("add_offset", 5.0), "'add_offset' must be 0"),
    "time units ms": (lambda f: f["channels/time"].attrs.__setitem__("units", "ms"), "'units' must be 's'"),
    "time shorter than the channels": (lambda f: f["channels/time"].resize((100,)), "/channels/time holds 100 samples"),
    "time ramp edited": (lambda f: f["channels/time"].__setitem__(-1, 7), "/channels/time must run from 0 to"),
    "channel detached from time": (lambda f: f["channels/accel"].dims[0].detach_scale(f["channels/time"]),
                                   "/channels/accel is not attached to the /channels/time dimension scale"),
    "import not an object": (lambda f: f.attrs.__setitem__("import", "[1, 2]"), "'import' must be a JSON object"),
    "float channel": (lambda f: (f["channels"].__delitem__("digital"),
                                 f["channels"].create_dataset("digital", data=np.zeros(f.attrs["n_samples"]))),
                      "must hold integer raw counts"),
    "unknown status": (lambda f: f.attrs.__setitem__("status", "done"), "status must be one of"),
}


@pytest.fixture(params=sorted(TAMPERS))
def tampered(request, recording, tmp_path) -> tuple[Path, str]:
    edit, expected = TAMPERS[request.param]
    path = tmp_path / "tampered.h5"
    shutil.copy(recording, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path, expected


def test_a_tampered_session_is_one_session_format_error(tampered):
    path, expected = tampered
    with pytest.raises(SessionFormatError) as ei:
        open_session(path)
    msg = str(ei.value)
    assert "\n" not in msg and str(path) in msg and expected in msg, msg


@pytest.mark.parametrize("command", [["info"], ["info", "--json"], ["export", "--csv", "{tmp}/out.csv"],
                                     ["analyze", "impacts", "--json"], ["analyze", "strain"], ["report"]])
def test_every_command_refuses_a_tampered_session_in_one_line(tampered, command, tmp_path):
    path, expected = tampered
    args = [a.replace("{tmp}", str(tmp_path)) for a in command]
    args = args[:1] + ([args[1], str(path)] + args[2:] if args[0] == "analyze" else [str(path)] + args[1:])
    if args[0] == "report":
        args += ["-o", str(tmp_path / "report.html")]
    result = CliRunner().invoke(app, args)
    err = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert result.exit_code == 2, (result.exit_code, result.stderr, result.stdout)
    assert len(err) == 1 and err[0].startswith("labrig: error:") and expected in err[0], err
    assert "Traceback" not in result.output and "internal error" not in result.output
    assert not (tmp_path / "out.csv").exists()


#: Tampers of a version-1 file (sample_data/, written before format 2): its own attribute names are checked.
V1_TAMPERS = {
    "missing scale": (lambda f: f["channels/accel"].attrs.__delitem__("scale"), "has no attribute 'scale'"),
    "scale nan": (lambda f: f["channels/accel"].attrs.__setitem__("scale", np.nan), "'scale' must be a finite"),
    "offset text": (lambda f: f["channels/tach"].attrs.__setitem__("offset", "0"), "'offset' must be a finite"),
}
V1_SESSION = Path(__file__).resolve().parent.parent / "sample_data" / "sim_277rpm_1mm_steel-5mm.h5"


@pytest.mark.parametrize("name", sorted(V1_TAMPERS))
def test_a_tampered_version_1_session_is_refused_too(name, tmp_path):
    edit, expected = V1_TAMPERS[name]
    path = tmp_path / "v1.h5"
    shutil.copy(V1_SESSION, path)
    with open_session(path) as s:  # untouched, it opens: version 1 names, no time scale
        assert s.format_version == 1 and s.channels["accel"].scale > 0 and "time" not in s.channels
    with h5py.File(path, "r+") as f:
        edit(f)
    with pytest.raises(SessionFormatError) as ei:
        open_session(path)
    assert "\n" not in str(ei.value) and expected in str(ei.value), str(ei.value)
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 2 and expected in result.stderr and "Traceback" not in result.output


def test_a_session_with_unknown_conditions_still_opens(recording, tmp_path):
    """A recording from a real port may not know its conditions: missing or null is accepted."""
    path = tmp_path / "unknown.h5"
    shutil.copy(recording, path)
    with h5py.File(path, "r+") as f:
        f.attrs["conditions"] = json.dumps({"speed_rpm": None, "coupler": None})
        for key in ("speed_rpm", "clearance_mm", "coupler"):
            del f.attrs[key]
    with open_session(path) as s:
        assert s.conditions["speed_rpm"] is None and "clearance_mm" not in s.conditions
        assert s.n_samples > 0
    result = CliRunner().invoke(app, ["info", str(path)])
    assert result.exit_code == 0, result.output


# ------------------------------------------------------------------ a session still being recorded (issue 9 #11)


@pytest.mark.slow
@pytest.mark.ci_step  # 5-11 s of subprocesses: CI runs it as a step of its own (.ci/run)
def test_export_and_analyze_on_a_live_session_say_the_data_is_partial(tmp_path):
    import signal
    import time

    out = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, "-m", "labrig", "acquire", "--simulate", "--duration", "60", "-o", str(out),
                             "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    runner = CliRunner()
    try:
        deadline = time.monotonic() + 60
        n = 0
        while n < 2.5 * 4098:  # a few revolutions flushed
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.3)
            try:
                with open_session(out) as s:
                    n = s.n_samples
            except SessionFormatError:
                pass
        live = {"export": runner.invoke(app, ["export", str(out), "--csv", str(tmp_path / "live.csv")]),
                "impacts": runner.invoke(app, ["analyze", "impacts", str(out), "--json"]),
                "strain": runner.invoke(app, ["analyze", "strain", str(out), "--json"]),
                "compare": runner.invoke(app, ["analyze", "compare", str(out), "--json"]),
                "report": runner.invoke(app, ["report", str(out), "-o", str(tmp_path / "live.html"), "--no-progress"])}
        assert proc.poll() is None  # still recording throughout
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    for name, result in live.items():
        assert result.exit_code == 0, (name, result.output)
        warnings = [ln for ln in result.stderr.splitlines() if ln.startswith("warning:")]
        assert len(warnings) == 1 and str(out) in warnings[0] and "still being recorded" in warnings[0] \
            and "partial" in warnings[0], (name, result.stderr)
    assert json.loads(live["impacts"].stdout)["partial"] is True
    assert json.loads(live["strain"].stdout)["partial"] is True
    assert json.loads(live["compare"].stdout)["partial"] == [str(out)]
    done = runner.invoke(app, ["analyze", "impacts", str(out), "--json"])  # closed now: no warning, not partial
    assert done.exit_code == 0 and "warning:" not in done.stderr and json.loads(done.stdout)["partial"] is False
