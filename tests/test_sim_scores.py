"""The detector on the realistic simulator (issue 11, "Must show"): precision and recall >= 0.95 at every speed,
clearance and fault level for impacts >= 10 x the noise; <= 1 false impact per 10 revolutions with ideal joints.
Scoring: tests/sim_scoring.py; the table in docs/analysis.md comes from benchmarks/score_simulator.py."""
from __future__ import annotations

import pytest

import sim_scoring as ss

SPEEDS, CLEARANCES = (277, 415, 554), (0.0, 0.5, 1.0)
FAULTS = ({"loss": 0.0}, {"loss": 0.01}, {"loss": 0.03}, {"loss": 0.0, "pulse_faults": 0.02})


def _check(row):
    if row["clearance"] == 0:
        assert row["false_per_10_rev"] <= 1.0, row
    else:
        assert row["n_big"] > 0.8 * row["n_rev"], row  # the impacts are there and counted
        assert row["precision"] >= 0.95 and row["recall"] >= 0.95, row
    if row["loss"] > 0:
        assert row["kept_fraction"] >= 0.95, row


@pytest.mark.parametrize("speed, clearance, coupler, fault", [
    (554, 1.0, "steel-5mm", {"loss": 0.03}), (277, 0.5, "aluminium-3mm", {"loss": 0.0, "pulse_faults": 0.02}),
    (415, 0.0, "steel-5mm", {"loss": 0.01})])
def test_realistic_simulator_subset(tmp_path, speed, clearance, coupler, fault):
    f = dict(fault)
    _check(ss.score_session(tmp_path, speed, clearance, coupler, loss=f.pop("loss"), duration_s=12.0, **f))


@pytest.mark.slow
@pytest.mark.parametrize("coupler", ["steel-5mm", "aluminium-3mm"])
@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("clearance", CLEARANCES)
@pytest.mark.parametrize("fault", FAULTS, ids=["clean", "loss1", "loss3", "pulses"])
def test_realistic_simulator_grid(tmp_path, coupler, speed, clearance, fault):
    f = dict(fault)
    _check(ss.score_session(tmp_path, speed, clearance, coupler, loss=f.pop("loss"), duration_s=20.0, **f))


@pytest.mark.parametrize("speed, clearance", [
    pytest.param(277, 0.5, marks=pytest.mark.xfail(
        strict=True, reason="recall 0.90: a sliding transient rings into the train (docs/analysis.md §2.2)")),
    (277, 1.0), (415, 0.5), (415, 1.0), (554, 0.5), (554, 1.0)])
def test_identified_rig_through_its_causal_chain(tmp_path, speed, clearance):
    # the identified rig's trains are one impact each through its causal chain (docs/model.md §D12); with the
    # zero-phase chain (3.2 ms episode gap) 415 rpm 1 mm scored precision 0.45, recall 0.11
    row = ss.score_session(tmp_path, speed, clearance, "steel-5mm", duration_s=12.0, model="identified")
    _check(row)


def test_realism_is_on_in_these_sessions():
    from labrig.drivers.simulator import SimConfig

    cfg = SimConfig()
    assert cfg.realism and all(cfg.effect(k) > 0 for k in ("mount", "hum", "drift", "spread", "jitter", "wobble",
                                                            "pulse_faults", "adc_noise"))


def test_detections_on_a_truth_transient_are_counted_apart():
    import numpy as np

    from labrig.analysis.signals.impact_clusters import in_intervals, score_impacts

    start, span = np.array([1.0, 2.0]), np.array([0.01, 0.01])
    t = np.array([0.9965, 0.998, 1.005, 1.0125, 2.0, 3.0])
    assert in_intervals(t, start, span, lead_s=0.003).tolist() == [False, True, True, False, True, False]
    assert not in_intervals(t, np.zeros(0), np.zeros(0), lead_s=0.003).any()
    # an interval inside a longer earlier one does not end the earlier one
    assert in_intervals(np.array([1.5]), np.array([1.0, 1.1]), np.array([1.0, 0.1])).tolist() == [True]
    # one true impact at 3.0: the detections on the transients are neither found nor false; 0.9965 and 1.0125 are false
    s = score_impacts(t, np.array([3.0]), tolerance_s=0.003, neutral=(start, span))
    assert (s["matched"], s["n_on_neutral"], s["recall"]) == (1, 3, 1.0)
    assert s["precision"] == 1 / 3  # 1 found of the 3 counted: 6 detected less 3 on transients
    assert score_impacts(t, np.array([3.0]), tolerance_s=0.003)["precision"] == 1 / 6


def test_the_analysis_scores_a_session_as_the_scorer_does(tmp_path):
    """`labrig analyze`'s precision is the scoring tables' (docs/analysis.md): detections on the truth's transients
    are counted apart in both (the analysis once counted them false: 0.46 where the table said 0.94)."""
    from labrig.analysis.pipeline import analyse_session

    row = ss.score_session(tmp_path, 277.0, 0.5, "steel-5mm", duration_s=6.0, seed=1, model="identified")
    a = analyse_session(next(tmp_path.glob("r_steel-5mm_277.0_0.5_*.h5")), params=ss.PARAMS)
    assert row["n_on_transient"] > 0 and a.score["n_on_neutral"] == row["n_on_transient"]
    assert a.score["precision"] == pytest.approx(row["precision"])
    assert a.score["precision"] > (a.score["matched"] / a.score["n_detected"])


@pytest.mark.slow
@pytest.mark.parametrize("speed", [415, 554])
def test_a_slide_below_the_visibility_rule_is_not_counted_false(tmp_path, speed):
    """Identified rig, aluminium-3mm, 0.5 mm: no impact; the sliding journal's transient records 0.92 / 0.84 x
    the visibility threshold and the detector finds it every revolution. The truth lists it as sub-visible
    (docs/model.md §D13): its detections are neither found nor false (precision 0.00 before)."""
    row = ss.score_session(tmp_path, speed, 0.5, "aluminium-3mm", duration_s=3.0, model="identified")
    assert row["n_true"] == 0 and row["n_transient_true"] == 0 and row["n_subvisible_true"] >= 20
    assert row["n_detected"] >= 19 and row["n_on_transient"] >= 0.95 * row["n_detected"]
    assert row["precision"] >= 0.95
