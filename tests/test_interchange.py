"""Sessions in and out of the ecosystem's tools: format v2 (CF attributes, time dimension scale) read by
xarray/h5netcdf, strain in µε and full time resolution in dataframe()/export, MAT and Parquet exports,
and `labrig import` of CSV/TSV, TDMS, MAT and WAV — round trips analysed with the real CLI."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import h5netcdf  # noqa: F401 - xarray's engine; in the test extra, so the witness can never skip
import h5py
import nptdms
import numpy as np
import pandas as pd
import pytest
import xarray as xr
from typer.testing import CliRunner

import labrig.acquisition as acq
from labrig.cli import app
from labrig.session import FORMAT_VERSION, ChannelSpec, SessionWriter, open_session

runner = CliRunner()
SAMPLE_DATA = Path(__file__).resolve().parent.parent / "sample_data"
CONDITIONS = ("--speed", "277", "--clearance", "1.0", "--coupler", "steel-5mm")


def _run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def _ok(*args: str):
    res = _run(*args)
    assert res.exit_code == 0, res.output
    return res


def _json(*args: str) -> dict:
    return json.loads(_ok(*args, "--json").stdout)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A simulated recording of 4 s (18 revolutions at 277 rpm, one impact each)."""
    out = tmp_path_factory.mktemp("rec") / "rec.h5"
    acq.acquire(simulate=True, speed_rpm=277, clearance_mm=1.0, coupler="steel-5mm", duration_s=4.0, output=out,
                rate="max")
    return out


def _compare(a, b, path: str = "", skip: tuple[str, ...] = ()) -> float:
    """Largest relative difference between two JSON results; exact for everything that is not a float."""
    worst = 0.0
    if isinstance(a, dict):
        for k in a:
            if k in skip:
                continue
            assert k in b, f"{path}/{k} missing"
            worst = max(worst, _compare(a[k], b[k], f"{path}/{k}", skip))
    elif isinstance(a, list):
        assert len(a) == len(b), f"{path}: {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            worst = max(worst, _compare(x, y, f"{path}[{i}]", skip))
    elif isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            assert math.isnan(a) and math.isnan(b), path
        elif a != b:
            worst = abs(a - b) / max(abs(a), abs(b))
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"
    return worst


# ------------------------------------------------------------------ format 2 in xarray


def _xarray_equals_dataframe(path: Path) -> int:
    """xarray (h5netcdf engine) shows the session's physical values on its time coordinate, equal to
    ``dataframe()``; returns the number of samples."""
    with open_session(path) as s:
        assert s.format_version == FORMAT_VERSION == 2
        df = s.dataframe(strain=False)
        channels = dict(s.channels)
    with xr.open_dataset(path, engine="h5netcdf", group="channels", phony_dims="access") as ds:
        assert list(ds.dims) == ["time"] and ds.sizes["time"] == len(df) > 0
        np.testing.assert_array_equal(ds["time"].to_numpy(), df["t_s"].to_numpy())
        assert ds["time"].attrs["units"] == "s" and set(ds.data_vars) == set(channels)
        for name, spec in channels.items():
            assert ds[name].dims == ("time",) and ds[name].dtype == np.float64
            np.testing.assert_array_equal(ds[name].to_numpy(), df[spec.physical_name].to_numpy())
            assert ds[name].attrs["units"] == spec.units
    return len(df)


def test_xarray_reads_physical_values_on_a_time_coordinate(recorded):
    _xarray_equals_dataframe(recorded)
    with xr.open_dataset(recorded, engine="h5netcdf", group="channels", phony_dims="access") as ds, \
            h5py.File(recorded, "r") as f:  # the raw counts are still what h5py sees, the CF packing decodes them
        a = f["channels/accel"]
        assert a.dtype == np.uint16 and ds["accel"].attrs["long_name"] == "accel_m_s2"
        np.testing.assert_array_equal(a[:] * a.attrs["scale_factor"] + a.attrs["add_offset"], ds["accel"].to_numpy())
        np.testing.assert_array_equal(ds["time"].to_numpy(), np.arange(a.shape[0]) * 0.000244)


def test_version_1_files_show_raw_counts_in_xarray():
    """Why format 2 exists: xarray on a version-1 file (sample_data/) decodes nothing and has no time axis."""
    path = SAMPLE_DATA / "sim_277rpm_1mm_steel-5mm.h5"
    with xr.open_dataset(path, engine="h5netcdf", group="channels", phony_dims="access") as ds:
        assert "time" not in ds.coords and ds["accel"].dtype == np.uint16


def test_time_scale_grows_while_a_live_reader_follows(tmp_path):
    """The time dimension scale is attached before SWMR starts and grows with every flush."""
    path = tmp_path / "live.h5"
    spec = [ChannelSpec("accel", "accel_m_s2", "m/s^2", 0.01, -327.68)]
    with SessionWriter(path, spec, chunk_samples=1024) as w:
        w.append(0, np.arange(3000, dtype=np.uint16)[:, None])
        w.flush()
        with h5py.File(path, "r", swmr=True) as f:
            t = f["channels/time"]
            assert t.shape == (3000,) and h5py.h5ds.is_scale(t.id)
            w.append(3000, np.arange(5000, dtype=np.uint16)[:, None])
            w.add_gap(9000, 100)
            w.flush()
            t.refresh()
            f["channels/accel"].refresh()
            assert t.shape == f["channels/accel"].shape == (9100,)
            np.testing.assert_array_equal(t[:], np.arange(9100))
            assert f["channels/accel"].dims[0][0].name == "/channels/time"


def test_version_1_sample_data_still_reads():
    for path in sorted(SAMPLE_DATA.glob("*.h5")):
        with h5py.File(path, "r") as f:
            assert int(f.attrs["format_version"]) == 1 and "time" not in f["channels"]
            first = next(iter(json.loads(f["channels"].attrs["order"])))
            ds = f["channels"][first]
            expect = ds[:100] * ds.attrs["scale"] + ds.attrs["offset"]
        with open_session(path) as s:
            assert s.format_version == 1 and s.status == "complete" and "time" not in s.channels
            np.testing.assert_array_equal(s.read(first, 0, 100)[first], expect)
        res = _run("analyze", "impacts", path, "--json")
        assert res.exit_code == 0, res.output


def test_recalibrating_a_version_1_file_keeps_its_attribute_names(tmp_path):
    import shutil

    from labrig.session import recalibrate

    path = tmp_path / "v1.h5"
    shutil.copy(SAMPLE_DATA / "sim_277rpm_1mm_steel-5mm.h5", path)
    recalibrate(path, "accel", scale=0.5, offset=-3.0)
    with h5py.File(path, "r") as f:
        a = f["channels/accel"].attrs
        assert (a["scale"], a["offset"]) == (0.5, -3.0) and "scale_factor" not in a
        raw = f["channels/accel"][:10]
    with open_session(path) as s:
        assert s.format_version == 1
        np.testing.assert_array_equal(s.read("accel", 0, 10)["accel"], raw * 0.5 - 3.0)


def test_a_version_1_writers_journal_recovers_into_format_2(tmp_path):
    """A journal left by a writer of format 1 (its HEAD says version 1), one record damaged: recover skips
    that record (a gap), and the rebuilt file is format 2, with the time scale, read by xarray."""
    from dataclasses import asdict

    from labrig.session import journal_path, recover
    from labrig.session.journal import _BLOCK_HEAD, Journal

    path = tmp_path / "old.h5"
    spec = ChannelSpec("accel", "accel_m_s2", "m/s^2", 0.01, -327.68)
    head = {"format": "labrig-session", "format_version": 1, "chunk_samples": 256, "event_names": ["crank_index"],
            "devices": {}, "channels": [asdict(spec)],
            "root_attrs": {"format": "labrig-session", "format_version": 1, "created_utc": "2026-12-01T10:00:00Z",
                           "labrig_version": "0.9", "sample_period_ns": 244000, "sample_period_s": 0.000244,
                           "status": "recording", "status_reason": "", "operator": "", "notes": "",
                           "transport_urls": [], "simulated": True, "rig": {}, "conditions": {}}}
    j = Journal(journal_path(path))
    j.write(b"HEAD", json.dumps(head).encode())
    for k in range(4):  # 4 blocks of 300 samples
        j.write(b"BLCK", _BLOCK_HEAD.pack(300 * k, 300), (np.arange(300 * k, 300 * (k + 1)) % 60000).astype(np.uint16))
    j.close()
    data = bytearray(journal_path(path).read_bytes())
    data[-900] ^= 0xFF  # inside the third block's counts
    journal_path(path).write_bytes(bytes(data))
    summary = recover(path)
    assert summary["n_samples"] == 1200 and summary["lost_samples"] == 300 and summary["damaged_records"] == 1
    with open_session(path) as s:
        assert s.format_version == FORMAT_VERSION and s.gaps.tolist() == [[600, 300]]
        raw = s.read("accel", raw=True)["accel"]
    np.testing.assert_array_equal(raw[:600], np.arange(600))
    np.testing.assert_array_equal(raw[900:], np.arange(900, 1200))
    assert _xarray_equals_dataframe(path) == 1200


# ------------------------------------------------------------------ strain and time resolution


def test_dataframe_strain_from_the_recorded_bridge_constants(recorded):
    with open_session(recorded) as s:
        cal = s.channels["strain_bridge"].calibration
        df = s.dataframe()
    assert df.attrs["units"]["strain_microstrain"] == "microstrain"
    assert cal["bridge"] == "half-bending"
    # half bridge in bending: eps = 2 V_r / GF, V_r = (V - V_zero) / (G V_ex) (NI tutorial 3642; lead term 1 + R_L/R_G)
    vr = (df["strain_bridge_V"].to_numpy() - cal["zero_offset_V"]) / (cal["gain"] * cal["excitation_V"])
    expect = 2 * vr * (1 + cal["lead_resistance_ohm"] / cal["gauge_resistance_ohm"]) / cal["gauge_factor"] * 1e6
    np.testing.assert_allclose(df["strain_microstrain"].to_numpy(), expect, rtol=1e-12, atol=1e-9)
    assert np.ptp(expect) > 10  # a real signal, not zeros


def test_unusable_bridge_constants_are_one_line_and_no_export(recorded, tmp_path):
    import shutil

    path = tmp_path / "bad-bridge.h5"
    shutil.copy(recorded, path)
    with h5py.File(path, "r+") as f:
        ds = f["channels/strain_bridge"]
        ds.attrs["calibration"] = json.dumps({**json.loads(ds.attrs["calibration"]), "gain": -5})
    res = _run("export", path, "--csv", tmp_path / "x.csv")
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert str(path) in res.output and "strain_bridge calibration cannot be used" in res.output and "gain" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad-bridge.h5"]
    with open_session(path) as s:  # the rest of the session still reads
        assert "strain_microstrain" not in s.dataframe(strain=False).columns


def test_export_keeps_every_timestamp_of_a_long_session(tmp_path):
    path = tmp_path / "long.h5"
    n = 500_000  # 122 s: past 100 s, where %.6g merged timestamps
    spec = [ChannelSpec("accel", "accel_m_s2", "m/s^2", 0.01, -327.68)]
    with SessionWriter(path, spec, journal=False) as w:
        w.append(0, (np.arange(n) % 65536).astype(np.uint16)[:, None])
    _ok("export", path, "--csv", tmp_path / "long.csv")
    t = pd.read_csv(tmp_path / "long.csv")["t_s [s]"].to_numpy()
    assert t.size == n and np.unique(t).size == n
    assert t[-1] > 100
    np.testing.assert_array_equal(t, np.arange(n) * 0.000244)


def test_export_never_overwrites_without_force(recorded, tmp_path):
    for opt, name in (("--csv", "x.csv"), ("--mat", "x.mat"), ("--parquet", "x.parquet")):
        target = tmp_path / name
        target.write_text("keep me")
        res = _run("export", recorded, opt, target)
        assert res.exit_code == 2 and "exists" in res.output and "--force" in res.output
        assert len(res.output.strip().splitlines()) == 1 and target.read_text() == "keep me"
        _ok("export", recorded, opt, target, "--force")
        assert target.stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.csv", "x.mat", "x.parquet"]  # no temporaries left


def test_mat_and_parquet_exports_hold_the_dataframe(recorded, tmp_path):
    from scipy.io import loadmat

    with open_session(recorded) as s:
        df = s.dataframe()
        crank = s.events("crank_index")
    _ok("export", recorded, "--mat", tmp_path / "s.mat", "--parquet", tmp_path / "s.parquet")
    m = loadmat(tmp_path / "s.mat", simplify_cells=True)
    for col in df.columns:
        np.testing.assert_array_equal(np.ravel(m[col]), df[col].to_numpy())
    assert m["units"]["accel_m_s2"] == "m/s^2" and m["sample_period_s"] == 0.000244
    np.testing.assert_array_equal(np.ravel(m["crank_index"]), crank)
    assert json.loads(m["labrig_session"])["calibration"]["strain_bridge"]["bridge"] == "half-bending"
    pq = pd.read_parquet(tmp_path / "s.parquet")
    pd.testing.assert_frame_equal(pq, df.reset_index(drop=True), check_exact=True)


def test_parquet_without_pyarrow_is_one_clear_line(recorded, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if not installed: `import pyarrow` raises ImportError
    res = _run("export", recorded, "--parquet", tmp_path / "s.parquet")
    assert res.exit_code == 2 and "pyarrow" in res.output and "labrig[parquet]" in res.output
    assert len(res.output.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


# ------------------------------------------------------------------ import round trips


def _analyses(path: Path) -> tuple[dict, dict]:
    return _json("analyze", "impacts", path), _json("analyze", "strain", path)


def test_round_trip_csv_and_mat_give_identical_analyses(recorded, tmp_path):
    imp0, str0 = _analyses(recorded)
    assert imp0["impact_summary"]["n_impacts"] >= 10 and str0["source"] == "bridge"
    with open_session(recorded) as s:
        cal = {k: v for k, v in s.channels["strain_bridge"].calibration.items()
               if k not in ("adc", "scale_per_count", "offset")}
        df0 = s.dataframe()
    toml = "[calibration.strain_bridge]\n" + "".join(
        f"{k} = {json.dumps(v)}\n" for k, v in cal.items())
    (tmp_path / "rig.toml").write_text(toml + "[rig]\nspeed_rpm = 277\nclearance_mm = 1.0\ncoupler = \"steel-5mm\"\n")
    _ok("export", recorded, "--csv", tmp_path / "s.csv", "--mat", tmp_path / "s.mat")
    _ok("import", tmp_path / "s.csv", "-o", tmp_path / "from_csv.h5", "--config", tmp_path / "rig.toml")
    _ok("import", tmp_path / "s.mat", "-o", tmp_path / "from_mat.h5")  # calibration and conditions from the file
    worst = {}
    for name in ("from_csv.h5", "from_mat.h5"):
        imp, st = _analyses(tmp_path / name)
        skip = ("path", "score", "truth_deg", "n_truth", "truth")
        worst[name] = (_compare(imp0, imp, skip=skip), _compare(str0, st, skip=skip))
        with open_session(tmp_path / name) as s:
            assert s.imported["format"] in ("csv", "mat") and s.sample_period_ns == 244_000
            np.testing.assert_array_equal(s.events("crank_index"), open_session(recorded).events("crank_index"))
            df = s.dataframe()
        for col in df0.columns:  # float64 rounding of count * scale + offset: relative to the channel's range, not
            # to each value (a value near zero carries the offset's rounding, ~1e-12 of full scale)
            scale = float(np.abs(df0[col].to_numpy()).max()) or 1.0
            np.testing.assert_allclose(df[col].to_numpy(), df0[col].to_numpy(), rtol=1e-13, atol=1e-12 * scale,
                                       err_msg=col)
    print("round trip: largest relative difference (impacts, strain)", worst)
    for imp_w, st_w in worst.values():  # float64 rounding of the count grid's reconstruction, nothing more
        assert imp_w < 1e-12 and st_w < 1e-12
    assert _xarray_equals_dataframe(tmp_path / "from_csv.h5") == len(df0)  # int32 counts decode in xarray too


def _sim_physical(recorded: Path):
    with open_session(recorded) as s:
        df = s.dataframe()
        crank = s.events("crank_index")
    return df, crank


def test_tdms_written_by_nptdms_is_imported_and_analysed(recorded, tmp_path):
    df, crank = _sim_physical(recorded)
    g = 9.80665
    pulse = np.where(df["digital_bits"].to_numpy() > 0, 5.0, 0.0)  # the index line as a 0/5 V analog channel
    props = {"wf_increment": 0.000244, "wf_start_offset": 0.0}
    with nptdms.TdmsWriter(tmp_path / "rig.tdms") as w:
        w.write_segment([
            nptdms.RootObject({"name": "run 7", "author": "lab"}),
            nptdms.GroupObject("Rig", {"operator": "B. Researcher"}),
            nptdms.ChannelObject("Rig", "Accel", df["accel_m_s2"].to_numpy() / g, {**props, "unit_string": "g"}),
            nptdms.ChannelObject("Rig", "Bridge", df["strain_bridge_V"].to_numpy() * 1e3, {**props, "unit_string": "mV"}),
            nptdms.ChannelObject("Rig", "Index", pulse, {**props, "unit_string": "V"}),
            nptdms.ChannelObject("Rig", "Tach", df["crank_speed_rpm"].to_numpy(), {**props, "unit_string": "rpm"}),
            nptdms.ChannelObject("Rig", "Motor", df["current_A"].to_numpy() * 1e3, {**props, "unit_string": "mA"}),
        ])
    out = tmp_path / "tdms.h5"
    summary = _json("import", tmp_path / "rig.tdms", "-o", out, "--map", "accel=Accel", "--map", "strain_bridge=Rig/Bridge",
                    "--map", "index=Index", "--map", "tach=Tach", "--map", "current=Motor", *CONDITIONS)
    assert summary["sample_period_ns"] == 244_000 and summary["crank_index_pulses"] == crank.size
    with open_session(out) as s:
        np.testing.assert_array_equal(s.events("crank_index"), crank)
        np.testing.assert_allclose(s.read("accel")["accel"], df["accel_m_s2"].to_numpy(), rtol=1e-12, atol=1e-9)
        assert s.source_metadata["file_properties"]["name"] == "run 7"
        assert s.source_metadata["groups"]["Rig"]["channels"]["Accel"]["unit_string"] == "g"
    imp0 = _json("analyze", "impacts", recorded)
    imp = _json("analyze", "impacts", out)
    assert len(imp0["impacts"]) >= 10
    assert [i["sample"] for i in imp["impacts"]] == [i["sample"] for i in imp0["impacts"]]
    assert _compare(imp0, imp, skip=("path", "score", "truth_deg", "n_truth", "truth", "saturation_fraction",
                                     "channels")) < 1e-9
    st = _json("analyze", "strain", out)
    assert st["peak_tension_microstrain"] == pytest.approx(_json("analyze", "strain", recorded)["peak_tension_microstrain"],
                                                           rel=1e-9)


def test_a_rate_the_format_can_store_is_kept_and_analysed(recorded, tmp_path):
    """10 kHz (100 000 ns) is kept as it is; the analysis runs on the session's own clock."""
    from scipy.signal import resample_poly

    df, crank = _sim_physical(recorded)
    up, down = 61, 25  # 4098.36 Hz * 61/25 = 10 000 Hz
    accel = resample_poly(df["accel_m_s2"].to_numpy(), up, down)
    n = accel.size
    idx = np.zeros(n)
    edges = np.ceil(crank * up / down).astype(int)
    for e in edges:  # loop over the index pulses (a few)
        idx[e:e + 10] = 1
    t = np.arange(n) * 1e-4
    pd.DataFrame({"Time (s)": t, "CH1 (m/s^2)": accel, "CH4 (V)": idx * 5}).to_csv(tmp_path / "scope.csv", index=False)
    out = tmp_path / "scope.h5"
    summary = _json("import", tmp_path / "scope.csv", "-o", out, "--map", "accel=CH1", "--map", "index=CH4", *CONDITIONS)
    assert summary["sample_period_ns"] == 100_000 and summary["resampled"] is None
    imp0, imp = _json("analyze", "impacts", recorded), _json("analyze", "impacts", out)
    t0 = np.array([i["t_s"] for i in imp0["impacts"]])
    t1 = np.array([i["t_s"] for i in imp["impacts"]])
    assert t0.size >= 10 and t1.size == t0.size
    # the same impacts, timed on the other clock: a wrong clock would move them by seconds (x 2.44). Since the
    # detector dates a bounce train at its first contact (analysis/signals/impact_episodes.py) the walk back
    # resolves on each session's own sample grid: at 10 kHz it finds the onset up to 3 samples of 4098 Hz
    # earlier (measured: -0.77 .. +0.03 ms, median |d| 0.3 ms); before that change all were within 2 samples
    d = np.abs(t1 - t0)
    assert np.max(d) < 1e-3 and np.median(d) < 2 * 0.000244, np.round((t1 - t0) * 1e3, 3).tolist()


def test_wav_at_44_1_khz_is_resampled_with_an_anti_alias_filter(tmp_path):
    from scipy.io import wavfile

    rate = 44_100
    t = np.arange(rate * 2) / rate
    low = 0.5 * np.sin(2 * np.pi * 100 * t)   # kept
    high = 0.3 * np.sin(2 * np.pi * 3000 * t)  # above the rig clock's Nyquist (2049 Hz): must be filtered out
    wavfile.write(tmp_path / "a.wav", rate, np.round((low + high) * 32767).astype(np.int16))
    out = tmp_path / "a.h5"
    summary = _json("import", tmp_path / "a.wav", "-o", out, "--map", f"accel=1:g*{1 / 32767!r}")
    rs = summary["resampled"]
    assert summary["sample_period_ns"] == 244_000 and rs["from_rate_Hz"] == pytest.approx(rate)
    assert rs["up"] * 244e-6 * rate == pytest.approx(rs["down"])
    with open_session(out) as s:
        assert s.imported["resampled"]["method"].startswith("scipy.signal.resample_poly")
        x = s.read("accel")["accel"] / 9.80665
    fs = 1 / 244e-6
    mid = x[500:-500]
    tt = np.arange(x.size)[500:-500] / fs
    # least-squares amplitude of the 100 Hz tone; the 3 kHz tone would alias to 1098 Hz: measure it there
    for f, expect in ((100.0, 0.5), (fs - 3000.0, 0.0)):
        basis = np.column_stack([np.sin(2 * np.pi * f * tt), np.cos(2 * np.pi * f * tt)])
        amp = np.hypot(*np.linalg.lstsq(basis, mid, rcond=None)[0])
        assert amp == pytest.approx(expect, abs=0.005), (f, amp)


# ------------------------------------------------------------------ bad files


def _accel_g(k):
    return round(2000 * math.sin(k / 9)) * 0.001  # a 1 mg grid, as from an ADC


GOOD = "t [s],a [g],i [V]\n" + "".join(f"{k * 0.000244!r},{_accel_g(k)!r},{5 if k % 800 < 5 else 0}\n"
                                        for k in range(3000))


def _line(text: str, k: int, new: str) -> str:
    """``text`` with the row of sample ``k`` (file line k + 2) replaced by ``new``."""
    lines = text.splitlines(keepends=True)
    lines[k + 1] = new + "\n"
    return "".join(lines)


@pytest.mark.parametrize("mutate, args, needles", [
    (lambda s: _line(s, 2, "0.000488,1,2,0"), (), ["line 4", "ragged", "4 fields"]),
    (lambda s: _line(s, 3, "0.000732,abc,0"), (), ["line 5", "column 'a'", "'abc' is not a number"]),
    (lambda s: s, ("--map", "accel=nope"), ["no column 'nope'", "--map"]),
    (lambda s: s, ("--map", "accel=a:furlongs"), ["unknown unit 'furlongs'", "m/s^2"]),
    (lambda s: s, ("--map", "accel=a:V"), ["not a unit of 'm/s^2'"]),
    (lambda s: s, ("--map", "accel=a", "--map", "tach=i"), ["unit 'V' is not a unit of 'rpm'"]),
    (lambda s: s, ("--map", "torque=a"), ["unknown channel 'torque'"]),
    (lambda s: _line(s, 4, "0.000976,,0"), (), ["line 6", "no number in column 'a'"]),
    (lambda s: _line(s, 6, "0.00999,0.1,0"), (), ["line 8", "not uniformly sampled", "--rate"]),
    (lambda s: _line(s, 2000, ""), (), ["line 2002 is empty"]),
    (lambda s: s, ("--speed", "9000"), ["speed must be"]),
    # wrong columns: a header of 3 names over rows of 4 fields is no header; the columns are then numbers
    (lambda s: "t [s],a [g],i [V]\n" + "".join(f"{k * 0.000244!r},0.1,0,7\n" for k in range(50)), (),
     ["no column 'a'", "'4'", "fix the --map entry"]),
    (lambda s: s.replace("a [g]", "a [furlongs]", 1), (), ["column 'a'", "unknown unit 'furlongs'", "use one of"]),
    (lambda s: s.replace("a [g]", "a", 1), (), ["column 'a' has no unit", "--map accel=a:UNIT"]),
])
def test_bad_files_get_one_line_and_leave_nothing(tmp_path, mutate, args, needles):
    src = tmp_path / "bad.csv"
    src.write_text(mutate(GOOD))
    maps = args if any(a == "--map" for a in args) else ("--map", "accel=a", "--map", "index=i", *args)
    res = _run("import", src, "-o", tmp_path / "out.h5", *maps)
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    if not any(a in ("--speed",) for a in args) and "torque=a" not in args:  # (those name the option, not the file)
        assert str(src) in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]  # nothing half-written


def test_a_failed_import_over_an_existing_session_keeps_it(tmp_path, monkeypatch):
    """--force replaces a session only once the new one is complete: an import that fails while it writes
    (here: the disk, after the first block) leaves the old session whole and no temporary file."""
    import labrig.importers.core as core

    src = tmp_path / "ok.csv"
    src.write_text(GOOD)
    out = tmp_path / "out.h5"
    _ok("import", src, "-o", out, "--map", "accel=a")
    before = out.read_bytes()

    def full_disk(writer, cols, gap, block=1 << 20):
        writer.append(0, np.stack([c[:100] for c in cols], axis=1))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(core, "_append_with_gaps", full_disk)
    res = _run("import", src, "-o", out, "--map", "accel=a", "--map", "index=i", "--force")
    assert res.exit_code == 1 and "No space left" in res.output and len(res.output.strip().splitlines()) == 1, res.output
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.csv", "out.h5"]
    with open_session(out) as s:
        assert s.status == "complete" and list(s.channels) == ["accel"]


def test_tdms_without_nptdms_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    src = tmp_path / "x.tdms"
    src.write_bytes(b"TDSm")
    monkeypatch.setitem(sys.modules, "nptdms", None)  # as if not installed: `import nptdms` raises ImportError
    res = _run("import", src, "-o", tmp_path / "x.h5", "--map", "accel=a:g")
    assert res.exit_code == 2 and "npTDMS" in res.output and "labrig[tdms]" in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1 and sorted(p.name for p in tmp_path.iterdir()) == ["x.tdms"]


def test_a_tdms_channel_the_file_lacks_is_named(tmp_path):
    with nptdms.TdmsWriter(tmp_path / "rig.tdms") as w:
        w.write_segment([nptdms.ChannelObject("Rig", "Accel", np.sin(np.arange(100.0)),
                                              {"wf_increment": 0.000244, "unit_string": "g"})])
    res = _run("import", tmp_path / "rig.tdms", "-o", tmp_path / "x.h5", "--map", "accel=Accel", "--map", "tach=Tach")
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert str(tmp_path / "rig.tdms") in res.output and "no column 'Tach'" in res.output and "'Rig/Accel'" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.tdms"]


def test_good_file_and_gap_rows(tmp_path):
    text = GOOD.splitlines(keepends=True)
    text[1001:1011] = [f"{k * 0.000244!r},,\n" for k in range(1000, 1010)]  # empty cells: a gap (as labrig export writes)
    src = tmp_path / "ok.csv"
    src.write_text("".join(text) + "\n\n")  # blank lines at the end are fine
    summary = _json("import", src, "-o", tmp_path / "ok.h5", "--map", "accel=a", "--map", "index=i")
    assert summary["gap_samples"] == 10 and summary["crank_index_pulses"] == 4
    with open_session(tmp_path / "ok.h5") as s:
        assert s.gaps.tolist() == [[1000, 10]]
        x = s.read("accel", mask_gaps=True)["accel"]
        np.testing.assert_allclose(x[:1000], [_accel_g(k) * 9.80665 for k in range(1000)], rtol=1e-13, atol=1e-13)
        assert np.isnan(x[1000:1010]).all()
        assert s.imported["quantisation"]["accel"] == "grid"
    res = _run("import", src, "-o", tmp_path / "ok.h5", "--map", "accel=a")
    assert res.exit_code == 2 and "exists" in res.output


def test_mat_v73_hdf5_file_is_read(recorded, tmp_path):
    """A MATLAB -v7.3 file is HDF5 behind a 512-byte text header; arrays are stored transposed."""
    df, crank = _sim_physical(recorded)
    path = tmp_path / "v73.mat"
    with h5py.File(path, "w", userblock_size=512) as f:
        data = np.column_stack([df["accel_m_s2"].to_numpy() / 9.80665, df["digital_bits"].to_numpy()])
        ds = f.create_dataset("data", data=data.T)  # MATLAB's n x 2 matrix, as h5py sees it
        ds.attrs["MATLAB_class"] = np.bytes_("double")
        f.create_dataset("fs", data=np.array([[1 / 0.000244]])).attrs["MATLAB_class"] = np.bytes_("double")
        f.create_dataset("label", data=np.array([[104, 105]], dtype=np.uint16)).attrs["MATLAB_class"] = np.bytes_("char")
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Wed Dec 16 12:00:00 2026 HDF5 schema 1.00 .")
    out = tmp_path / "v73.h5"
    summary = _json("import", path, "-o", out, "--map", "accel=data(:,1):g", "--map", "digital=data[2]")
    assert summary["sample_period_ns"] == 244_000 and summary["crank_index_pulses"] == crank.size
    with open_session(out) as s:
        np.testing.assert_array_equal(s.events("crank_index"), crank)
        np.testing.assert_allclose(s.read("accel")["accel"], df["accel_m_s2"].to_numpy(), rtol=1e-12, atol=1e-9)
        assert s.source_metadata["matrices"]["data"] == [df.shape[0], 2]
    res = _run("import", path, "-o", tmp_path / "x.h5", "--map", "accel=data[3]:g")
    assert res.exit_code == 2 and "no column 'data[3]'" in res.output and not (tmp_path / "x.h5").exists()


@pytest.mark.slow
def test_every_analysis_command_reads_an_imported_session(tmp_path):
    """overlay, compare and report (besides impacts and strain, tested above) on a CSV import of a recording:
    compare's numbers equal the original's, except the scores against the simulator's truth and the
    simulated / recorded kind (neither is exported: the import is a recording)."""
    original = SAMPLE_DATA / "sim_277rpm_1mm_steel-5mm.h5"
    _ok("export", original, "--csv", tmp_path / "s.csv")
    _ok("import", tmp_path / "s.csv", "-o", tmp_path / "imp.h5", *CONDITIONS)
    _ok("analyze", "overlay", tmp_path / "imp.h5", "--plot", tmp_path / "overlay.png")
    _ok("report", tmp_path / "imp.h5", "-o", tmp_path / "report.html")
    assert (tmp_path / "overlay.png").stat().st_size > 10_000 and "imp.h5" in (tmp_path / "report.html").read_text()
    rows = {Path(r["path"]).name: r for r in _json("analyze", "compare", original, tmp_path / "imp.h5")["sessions"]}
    worst = _compare(rows[original.name], rows["imp.h5"], skip=("path", "precision", "recall", "score", "truth",
                                                                  "n_truth", "simulated", "kind", "source"))
    assert rows["imp.h5"]["kind"] == "recorded" and rows[original.name]["kind"] == "simulated"
    assert worst < 1e-12


@pytest.mark.parametrize("name, args, needle", [
    ("x.mat", (), "not a readable MAT file"),
    ("x.wav", (), "not a readable WAV file"),
    ("x.tdms", (), "not a readable TDMS file"),
    ("x.png", (), "unknown format (suffix '.png')"),
    ("x.csv", ("--format", "xyz"), "unknown format (--format 'xyz')"),
])
def test_a_file_that_is_not_its_format_is_one_line(tmp_path, name, args, needle):
    src = tmp_path / name
    src.write_bytes(b"this is not a recording\n" * 40)
    res = _run("import", src, "-o", tmp_path / "x.h5", "--map", "accel=1:g", *args)
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert str(src) in res.output and needle in res.output, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]
