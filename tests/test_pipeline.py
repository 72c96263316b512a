"""Session-aware analysis (analysis/pipeline/, overlay.py, campaign.py, report.py) on real simulated sessions.

Sessions are recorded once per module with ``acquire(simulate=True, rate="max")`` (real HDF5 files through the
real wire protocol); one is rewritten with SessionWriter to carry a gap, a missed and a doubled index pulse.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from labrig.acquisition import acquire
from labrig.analysis.signals.cycles import resample_to_angle, crank_angle
from labrig.analysis.signals.impact_clusters import score_impacts
from labrig.analysis.pipeline import PipelineParams, analyse_session
from labrig.demo import write_outputs
from labrig.drivers.simulator import MotorDrive
from labrig.errors import AnalysisError, SessionFormatError, UsageError
from labrig.rig import Conditions
from labrig.session import SessionWriter, open_session

FS = 1 / 0.000244


def _record(directory, speed, clearance, coupler="steel-5mm", n=None, seed=1):
    path = directory / f"s_{coupler}_{speed}_{clearance}_{n}_{seed}.h5"
    acquire(simulate=True, rate="max", n_samples=n or int(8 * FS), speed_rpm=speed, clearance_mm=clearance,
            coupler=coupler, output=path, seed=seed)
    return path


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    d = tmp_path_factory.mktemp("pipeline")
    return {
        "554_0.5": _record(d, 554, 0.5, coupler="aluminium-3mm"),
        "277_0.5": _record(d, 277, 0.5),
        "277_1.0": _record(d, 277, 1.0, n=int(6 * FS)),
        "415_0": _record(d, 415, 0.0),
        # representative subset of the slow grid (12 s each; the 8 s sessions above serve the other tests)
        "s277_0.5": _record(d, 277, 0.5, n=int(12 * FS), seed=3),
        "s277_1.0": _record(d, 277, 1.0, n=int(12 * FS), seed=3),
        "s554_0.5": _record(d, 554, 0.5, n=int(12 * FS), seed=3),
        "s554_1.0": _record(d, 554, 1.0, n=int(12 * FS), seed=3),
        "s554_0": _record(d, 554, 0.0, n=int(12 * FS), seed=3),
        "dir": d,
    }


@pytest.fixture(scope="module")
def analysed(sessions):
    return {k: analyse_session(v) for k, v in sessions.items() if k != "dir"}


# ---------------------------------------------------------------------------------------------- streaming
def test_chunked_equals_in_memory_at_awkward_boundaries(sessions):
    path = sessions["277_1.0"]
    with open_session(path) as s:
        n = s.n_samples
    whole = analyse_session(path, chunk_samples=n + 10)
    # 5003 samples: not a multiple of the revolution (~887 samples), of the 4096 HDF5 chunk or of anything else
    parts = analyse_session(path, chunk_samples=5003)
    assert len(whole.impacts) > 10
    np.testing.assert_array_equal(parts.impacts.sample, whole.impacts.sample)
    np.testing.assert_array_equal(parts.impacts.revolution, whole.impacts.revolution)
    np.testing.assert_allclose(parts.impacts.crank_angle_deg, whole.impacts.crank_angle_deg, rtol=0, atol=1e-9)
    np.testing.assert_allclose(parts.impacts.peak_m_s2, whole.impacts.peak_m_s2, rtol=0, atol=1e-9)
    for key in ("peak_tension_microstrain", "peak_compression_microstrain"):
        np.testing.assert_allclose(parts.strain["per_revolution"][key], whole.strain["per_revolution"][key], atol=1e-9)
    np.testing.assert_allclose(parts.torque["per_revolution"]["max_Nm"], whole.torque["per_revolution"]["max_Nm"], atol=1e-12)
    for key in ("accel", "strain", "torque", "speed"):
        assert parts.profiles[key]["n"] == whole.profiles[key]["n"]
        np.testing.assert_allclose(parts.profiles[key]["mean"], whole.profiles[key]["mean"], rtol=1e-9, atol=1e-9)
    assert parts.impact_summary["impacts_per_revolution"] == whole.impact_summary["impacts_per_revolution"]
    assert parts.strain["bridge"]["zero_V"] == whole.strain["bridge"]["zero_V"]


def test_chunk_size_is_validated(sessions):
    with pytest.raises(UsageError):
        analyse_session(sessions["277_1.0"], chunk_samples=10)


# ---------------------------------------------------------------------------------------------- impacts
@pytest.mark.parametrize("key", ["554_0.5", "277_0.5", "s277_0.5", "s277_1.0", "s554_0.5", "s554_1.0"])
def test_impacts_scored_against_truth(analysed, key):
    """Representative subset of the target grid (aluminium-3mm 554 rpm 0.5 mm; steel-5mm 277 and 554 rpm at
    0.5 and 1 mm, where the stick-slip ripple made the noise-only detector's precision 0.5-0.8); the whole grid
    is test_grid_scores (slow)."""
    a = analysed[key]
    assert a.score is not None
    assert a.score["precision"] >= 0.95 and a.score["recall"] >= 0.95, a.score
    # one impact per revolution near the model's impact angle
    assert a.impact_summary["impacts_per_revolution"] == pytest.approx(1.0, abs=0.05)
    model = a.predictions["model_deg"]
    assert model, "the clearance model predicts impacts at 554 rpm, 0.5 mm"
    off = [r["offset_deg"] for r in a.predictions["vs_model"]]
    assert min(abs(o) for o in off) < 8.0


@pytest.mark.parametrize("key", ["415_0", "s554_0"])
def test_ideal_joint_has_almost_no_false_impacts(analysed, key):
    a = analysed[key]
    n_rev = a.crank["n_revolutions"]
    assert n_rev > 40
    assert len(a.impacts) <= n_rev / 10
    assert a.predictions["model_deg"] == []
    assert len(a.predictions["impact_rule_deg"]) >= 2  # the rule always predicts sign changes of M_A


def test_ripple_is_signal_but_not_an_impact(analysed, sessions):
    """The journal's stick-slip chatter is found as transients above the noise floor (it is signal) but forms
    minor clusters (median size below min_cluster_fraction x the impact cluster's): counting every transient
    misses the precision target, the impact clusters meet it — with no model. The model stays available as an
    optional aid (the former rigid-body scale, at the measured crank speed) and then gives the same impacts."""
    a = analysed["s554_1.0"]
    assert a.params.impacts.ideal_peak_m_s2 is None  # model-free by default
    every = score_impacts(a.transients.t_s, a.truth_impacts["t_s"])
    assert every["recall"] >= 0.95 and every["precision"] < 0.8, every
    assert a.score["precision"] >= 0.95 and a.score["recall"] >= 0.95, a.score
    minor = a.impact_summary["minor_transients"]["clusters"]
    assert minor and max(c["per_revolution"] for c in minor) > 0.9  # chatter in every revolution
    big = max(c["size_median_m_s2"] for c in a.impact_summary["clusters"])
    assert all(c["size_median_m_s2"] < a.params.min_cluster_fraction * big for c in minor)
    aided = analyse_session(sessions["s554_1.0"], params=PipelineParams(ideal_joint_baseline=True))
    peak = aided.params.impacts.ideal_peak_m_s2
    assert peak == pytest.approx(481.0, rel=0.02)  # steel-5mm at the measured ~554 rpm: alpha4 (L4 - 20 mm) peak
    assert np.all(aided.transients.excess_m_s2 >= aided.params.impacts.min_excess_fraction * peak)
    assert aided.score["precision"] >= 0.95 and aided.score["recall"] >= 0.95, aided.score
    np.testing.assert_array_equal(aided.impacts.revolution, a.impacts.revolution)
    # the baseline with a scale given (it was a NameError): subtracted all the same, the given scale kept
    given = analyse_session(sessions["s554_1.0"], params=PipelineParams(
        ideal_joint_baseline=True, impacts=dataclasses.replace(a.params.impacts, ideal_peak_m_s2=peak)))
    assert given.params.impacts.ideal_peak_m_s2 == peak
    np.testing.assert_array_equal(given.transients.sample, aided.transients.sample)


def test_ideal_joint_curve_is_the_models():
    from labrig.analysis.pipeline import _ideal_joint_curve
    from labrig.analysis.model.response import steady_state_cycle

    for coupler, speed in (("steel-5mm", 277.0), ("aluminium-3mm", 554.0)):
        grid, a, peak = _ideal_joint_curve({"speed_rpm": speed, "coupler": coupler})
        cyc = steady_state_cycle(speed, 0.0, coupler)
        np.testing.assert_allclose(grid, cyc.crank_angle_rad, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a, cyc.follower_accel_m_s2, rtol=1e-9, atol=1e-9)
        assert peak == pytest.approx(np.abs(cyc.follower_accel_m_s2).max())
    assert _ideal_joint_curve({"speed_rpm": 277.0}) is None


def test_impacts_annotated_with_revolution_and_angle(analysed, sessions):
    a = analysed["277_1.0"]
    imp = a.impacts
    assert len(imp) > 0
    with open_session(sessions["277_1.0"]) as s:
        pulses = s.events("crank_index")
        truth_angle = s.truth["crank_angle_deg"]
    # the revolution of an impact is the number of index pulses before it, minus one
    np.testing.assert_array_equal(imp.revolution, np.searchsorted(pulses, imp.sample, side="right") - 1)
    # crank angle against the simulator's true crank angle (angle 0 at the index pulse, pulse lasts < 1 sample)
    true_deg = np.mod(truth_angle[imp.sample], 360.0)
    diff = (imp.crank_angle_deg - true_deg + 180) % 360 - 180
    assert np.abs(diff).max() < 2.0


# ---------------------------------------------------------------------------------------------- strain / torque
def test_strain_from_bridge_matches_true_strain(sessions):
    path = sessions["277_1.0"]
    with open_session(path) as s:
        true = s.truth["strain_microstrain"].astype(float)
        cal = s.channels["strain_bridge"].calibration
        pulses = s.events("crank_index")
    a = analyse_session(path, params=PipelineParams(strain_zero="calibration"))
    b = a.strain["bridge"]
    assert b["type"] == "half-bending" and b["zero_V"] == pytest.approx(cal["zero_offset_V"])
    assert b["gain"] == cal["gain"] and b["gauge_factor"] == cal["gauge_factor"]
    df = a.strain["per_revolution"]
    starts = df["start_sample"].to_numpy()
    true_max = np.array([true[s0:s1].max() for s0, s1 in zip(starts, starts + np.diff(pulses)[:len(starts)])])
    # noise 4 mV at the amplifier = 1.6 microstrain rms: the peak of ~900 noisy samples sits ~3-5 rms higher
    d = df["peak_tension_microstrain"].to_numpy() - true_max
    assert np.all(np.abs(d) < 10.0) and abs(np.median(d)) < 8.0
    # the default tare (first revolution mean) removes the first revolution's mean strain as well
    default = analyse_session(path)
    first = true[pulses[0]:pulses[1]].mean()
    shift = default.strain["per_revolution"]["mean_microstrain"].to_numpy() - df["mean_microstrain"].to_numpy()
    np.testing.assert_allclose(shift, -first, atol=0.5)


def test_torque_from_current_matches_kinetostatic_truth(analysed, sessions):
    a = analysed["415_0"]
    with open_session(sessions["415_0"]) as s:
        true_T = s.truth["input_torque_Nm"].astype(float)
        n = s.n_samples
        pulses = s.events("crank_index")
    crank = crank_angle(n, pulses)
    true_prof = resample_to_angle(true_T, crank, n_bins=a.params.n_bins).mean
    meas = a.profiles["torque"]["mean"]
    # the current follows the torque through a 60 Hz drive bandwidth; the ideal-joint torque has no content there
    assert np.sqrt(np.mean((meas - true_prof) ** 2)) < 0.05 * np.ptp(true_prof)
    # the default Kt is the motor's, the one the simulated drive draws its current with
    kt = MotorDrive().torque_constant_Nm_per_A
    assert a.torque["constants"]["kt_Nm_per_A"] == kt
    # the torque is proportional to Kt: the same current with Kt/2 reads half the torque
    halved = analyse_session(sessions["415_0"], params=PipelineParams(kt_Nm_per_A=0.5 * kt))
    assert halved.torque["peak_Nm"] == pytest.approx(0.5 * a.torque["peak_Nm"], rel=1e-9)


# ---------------------------------------------------------------------------------------------- quality
@pytest.fixture(scope="module")
def damaged(sessions):
    """The 554 rpm session rewritten with a gap, one index pulse removed and one doubled."""
    src = sessions["554_0.5"]
    dst = sessions["dir"] / "damaged.h5"
    with open_session(src) as s:
        specs = list(s.channels.values())
        raw = np.column_stack([s.read(c.name, raw=True)[c.name] for c in specs])
        pulses = s.events("crank_index")
        conditions, rig = s.conditions, s.rig
        truth = s.truth
    g0, gn = 10_000, 600
    raw[g0:g0 + gn] = 0
    removed = int(pulses[5])
    doubled = int(pulses[9] + 7)
    ev = np.sort(np.concatenate((np.delete(pulses, 5), [doubled])))
    with SessionWriter(dst, specs, conditions=conditions, rig=rig, simulated=True, journal=False) as w:
        w.append(0, raw[:g0])
        w.add_gap(g0, gn, "test gap")
        w.append(g0 + gn, raw[g0 + gn:])
        w.add_events("crank_index", ev)
        w.write_truth({"impact_t_s": truth["impact_t_s"]})
    return dst, removed, doubled, (g0, gn)


def test_quality_reports_gap_missed_and_doubled_pulse(damaged):
    path, removed, doubled, (g0, gn) = damaged
    a = analyse_session(path, chunk_samples=4096)
    q = a.quality
    assert q["n_gaps"] == 1 and q["gap_samples"] == gn
    assert a.crank["spurious_pulses"] == [doubled]
    assert len(a.crank["missed_pulses"]) == 1 and abs(a.crank["missed_pulses"][0] - removed) <= 3
    # gap samples (raw 0 = the negative rail) are not counted as saturation, and do not make impacts
    assert q["saturation_fraction"]["accel"] == 0.0
    # the gap masks locally: nothing is reported inside it or its guard band, and what is reported beside it
    # (within 200 samples) is a true impact, not a ringing of the gap's edges
    g = a.quality["gap_guard_s"] * FS
    assert 0 < g < 40
    assert not np.any((a.transients.sample >= g0 - g) & (a.transients.sample < g0 + gn + g))
    near = np.flatnonzero((a.impacts.sample > g0 - 200) & (a.impacts.sample < g0 + gn + 200))
    assert set(near.tolist()) <= set(a.score["pairs"][:, 0].tolist())
    assert a.score["precision"] >= 0.95 and a.score["recall"] >= 0.95
    assert a.crank["n_revolutions"] < analyse_session(path).crank["n_pulses"]  # revolutions with the gap left out


def test_not_a_session_is_session_format_error(tmp_path):
    bad = tmp_path / "x.h5"
    bad.write_bytes(b"not hdf5")
    with pytest.raises(SessionFormatError):
        analyse_session(bad)


def test_session_without_pulses_is_analysis_error(tmp_path, sessions):
    with open_session(sessions["415_0"]) as s:
        specs = list(s.channels.values())
        raw = np.column_stack([s.read(c.name, 0, 5000, raw=True)[c.name] for c in specs])
    p = tmp_path / "nopulse.h5"
    with SessionWriter(p, specs, journal=False) as w:
        w.append(0, raw)
    with pytest.raises(AnalysisError, match="index pulse"):
        analyse_session(p)


# ---------------------------------------------------------------------------------------------- summaries and outputs
def test_as_dict_is_json_and_text_lines_say_what_matters(analysed):
    a = analysed["554_0.5"]
    d = json.loads(json.dumps(a.as_dict(), allow_nan=False))
    for key in ("impacts", "impacts_per_revolution", "predicted_impact_angles_deg", "score", "peak_tension_microstrain",
                "peak_compression_microstrain", "bridge", "torque", "quality"):
        assert key in d
    assert set(d["impacts"][0]) >= {"t_s", "revolution", "crank_angle_deg", "peak_m_s2", "prominence_m_s2"}
    text = "\n".join(a.text_lines())
    for needle in ("per revolution", "precision", "recall", "impact rule", "peak tension", "torque"):
        assert needle in text


def test_write_outputs_and_figures(analysed, sessions, tmp_path):
    from matplotlib.image import imread

    a = analysed["277_1.0"]
    files = write_outputs(sessions["277_1.0"], a, tmp_path / "out")
    assert set(files) == {"overlay", "impacts", "report"}
    for label in ("overlay", "impacts"):
        img = imread(files[label])
        assert 400 <= img.shape[0] <= 2000 and 600 <= img.shape[1] <= 2000
        assert img.std() > 0.05  # not blank
    html = files["report"].read_text()
    assert html.count("data:image/png;base64,") >= 1 and "<script" not in html
    assert "precision" in html and "half-bending" in html and "Data quality" in html


def test_overlay_axes_and_model_text(analysed):
    from labrig.analysis.overlay import plot_overlay

    fig = plot_overlay(analysed["277_1.0"])
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 3
    labels = [ax.get_ylabel() for ax in axes]
    assert "follower acceleration (m/s²)" in labels and "coupler strain (µε)" in labels and "crank torque (N·m)" in labels
    assert axes[-1].get_xlabel().startswith("crank angle")
    assert "model:" in axes[0].get_title(loc="left") and "L1..L4" in axes[0].get_title(loc="left")
    legend = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert any("impact rule" in t for t in legend) and any("ideal joint" in t for t in legend)


def test_campaign_table_and_grids(analysed, tmp_path):
    from labrig.analysis.campaign import campaign_table, plot_clearance_grid, plot_coupler_comparison, plot_strain_grid

    base = [analysed[k] for k in ("554_0.5", "277_0.5", "277_1.0", "415_0")]
    df = campaign_table(base)
    assert len(df) == 4 and list(df["coupler"]) == ["aluminium-3mm"] + ["steel-5mm"] * 3
    assert list(df["clearance_mm"][1:]) == [0.0, 0.5, 1.0]
    row = df[df["speed_rpm"] == 554].iloc[0]
    assert row["impacts_per_revolution"] == pytest.approx(1.0, abs=0.05)
    assert row["peak_accel_m_s2"] > df[df["speed_rpm"] == 415].iloc[0]["peak_accel_m_s2"]
    assert (df["peak_torque_Nm"] > 0).all() and (df["peak_strain_microstrain"] > 0).all()
    assert plot_clearance_grid(base, path=tmp_path / "g.png") is not None
    assert (tmp_path / "g.png").stat().st_size > 10_000
    assert plot_coupler_comparison(base) is None  # no flexible coupler at 1 mm
    assert plot_coupler_comparison(base, clearance_mm=0.5) is None  # no rigid one at 554 rpm 0.5 mm
    assert plot_strain_grid(base) is not None


# ---------------------------------------------------------------------------------------------- full grid (slow)
GRID = [(c, s, cl)
        for c in ("steel-5mm", "aluminium-4mm", "aluminium-3mm", "steel-2mm", "steel-1.5mm")
        for s in (277, 415, 554) for cl in (0.0, 0.5, 1.0)]


@pytest.mark.slow
@pytest.mark.parametrize("coupler,speed,clearance", GRID)
def test_grid_scores(tmp_path, coupler, speed, clearance):
    """Targets: precision and recall >= 0.95 with clearance; <= 1 false impact per 10 revolutions without."""
    a = analyse_session(_record(tmp_path, speed, clearance, coupler=coupler, n=int(20 * FS)))
    if clearance == 0:
        assert len(a.impacts) <= a.crank["n_revolutions"] / 10
    else:
        assert a.score["precision"] >= 0.95 and a.score["recall"] >= 0.95, (a.score, a.impact_summary["cluster_angles_deg"])


def test_revolution_matrices_equal_resample_to_angle(sessions):
    from labrig.analysis.pipeline import _rev_matrices

    with open_session(sessions["277_1.0"]) as s:
        a = s.read("accel")["accel"]
        t = s.read("tach")["tach"]
        pulses = s.events("crank_index")
    crank = crank_angle(a.size, pulses, speed_rpm=t)
    ref = resample_to_angle(a, crank, n_bins=500)
    got = _rev_matrices({"accel": a}, crank, 500, ref.revolutions)["accel"]
    np.testing.assert_allclose(got, ref.matrix, rtol=0, atol=1e-9)


def test_model_session_uses_physical_strain_and_torque_channels(tmp_path):
    from labrig.analysis.model.kinetostatics import kinetostatics
    from labrig.analysis.model.mechanism import default_mechanism
    from labrig.model_session import simulate_model_session

    path = tmp_path / "model.h5"
    simulate_model_session(path, Conditions(277.0, 0.0), duration_s=1.0)
    a = analyse_session(path)
    assert a.strain["source"] == "channel" and a.strain["bridge"]["type"].startswith("none")
    assert a.torque["source"] == "input_torque channel" and a.torque["constants"] is None
    assert len(a.impacts) == 0 and a.crank["n_revolutions"] >= 3
    # the torque channel is the kinetostatic T2: its peak over the cycle
    grid = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    t2 = kinetostatics(default_mechanism("steel-5mm"), grid, 277.0 * np.pi / 30).T2
    assert a.torque["peak_Nm"] == pytest.approx(t2.max(), rel=0.01)
