"""Impacts as contact episodes (docs/model.md §D11) and the simulated devices playing a clockwise model forward
in time."""
from __future__ import annotations

import numpy as np
import pytest

from labrig.analysis.model import response as R


def test_contact_episodes_split_where_the_onsets_are_a_gap_apart():
    on = np.array([0.0, 1e-3, 2.5e-3, 9e-3, 9.5e-3, 30e-3])
    assert R.contact_episodes(on, 3.2e-3) == [(0, 2), (3, 4), (5, 5)]
    assert R.contact_episodes(on, 0.4e-3) == [(i, i) for i in range(6)]
    assert R.contact_episodes(np.zeros(0), 3.2e-3) == []


def test_episode_gap_is_the_chains_ring_down():
    g900, g1800 = R.episode_gap_s(900.0), R.episode_gap_s(1800.0)
    assert 2.5e-3 < g900 < 4e-3
    assert g900 / g1800 == pytest.approx(2.0, rel=0.03)  # a ring-down scales as 1 / bandwidth
    assert R.episode_gap_s(900.0, 0.01) > R.episode_gap_s(900.0, 0.1)


def test_causal_chain_rings_after_the_contact_only():
    # the identified rig's chain (labrig.rig.DAQ_CHAIN_PHASE): the raised-cosine gain with its minimum phase
    n = 1 << 14
    x = np.zeros(n)
    x[n // 4] = 1.0
    y, z = R.lowpass_periodic(x, 900.0, "minimum"), R.lowpass_periodic(x, 900.0)
    assert np.abs(y[:n // 4]).max() < 1e-3 * np.abs(y).max()          # nothing before the contact ...
    assert np.abs(z[n // 4 - 40:n // 4 - 2]).max() > 0.05 * np.abs(z).max()  # ... the zero-phase one rings there
    # the same gain, down to the stop band's floor (the 16-bit ADC's resolution)
    assert np.allclose(np.abs(np.fft.rfft(y)), np.maximum(np.abs(np.fft.rfft(z)), R.CHAIN_STOPBAND), atol=1e-9)
    with pytest.raises(ValueError):
        R.lowpass_periodic(x, 900.0, "linear")


def test_causal_chains_gap_lies_beyond_a_bounce_trains_spacing():
    # all its ringing comes after the contact: the causal chain's ring-down is > 2 x the zero-phase one's, and at
    # the identified 900 Hz longer than the 2-5 ms in which the bounces of one train follow each other (the
    # independent corpus, tests/independent_signals.py): the model's episodes and the record's bursts agree
    g_min, g_zero = R.episode_gap_s(900.0, phase="minimum"), R.episode_gap_s(900.0)
    assert g_min > 2 * g_zero and g_min > 5e-3
    assert g_min / R.episode_gap_s(1800.0, phase="minimum") == pytest.approx(2.0, rel=0.03)


def test_episode_impacts_date_a_train_at_its_first_contact():
    n, w = 3600, 2 * np.pi  # one revolution per second: crank angle (rad) = time (s) x 2 pi
    excess = np.zeros(n)
    excess[int(0.30 * n):int(0.32 * n)] = 50.0   # the train's burst
    excess[int(0.70 * n)] = 5.0                  # a contact too small to be seen
    on = np.array([0.300, 0.3005, 0.3012, 0.70])
    ang, force, size, span = R.episode_impacts(excess, 10.0, on, on + 1e-4, np.array([9.0, 7.0, 3.0, 1.0]), w,
                                               2e-3)
    assert ang == pytest.approx([0.300 * w]) and force.tolist() == [9.0] and size.tolist() == [50.0]
    assert span[0] == pytest.approx((0.3012 + 1e-4 + 2e-3 - 0.300) * w)


@pytest.fixture(scope="module")
def identified():
    return R.identified_cycle(277.0, 1.0, "steel-5mm")


def test_identified_impacts_are_contact_episodes(identified):
    c = identified
    gap = c.params["episode_gap_s"]
    assert c.params["impact_bandwidth_hz"] == 900.0 and c.params["chain_phase"] == "minimum"
    assert gap == R.episode_gap_s(900.0, phase="minimum")
    onsets = c.contact_onset_angle_rad
    assert c.impact_angles_rad.size >= 1 and onsets.size > 3 * c.impact_angles_rad.size  # trains of bounces
    for a in c.impact_angles_rad:   # every impact is dated at a contact onset ...
        assert np.min(np.abs(onsets - a)) < 1e-9
    # ... that follows the contact before it by at least the gap (the first of a train)
    w = 277.0 * 2 * np.pi / 60
    for a in c.impact_angles_rad:
        i = int(np.argmin(np.abs(onsets - a)))
        if i > 0:
            assert abs(onsets[i] - onsets[i - 1]) / w >= gap
    assert c.impact_span_rad.size == c.impact_angles_rad.size and np.all(c.impact_span_rad > 0)


def test_simulator_plays_a_clockwise_model_forward_in_time(identified):
    from labrig.drivers.simulator import RigSignals, SimConfig
    from labrig.rig import Conditions

    s = RigSignals(SimConfig(conditions=Conditions(277.0, 1.0, "steel-5mm"), model="identified", realism=False))
    played = s.cycle
    assert identified.params["direction"] == -1 and played.params["direction"] == 1
    # the played crank angle increases with time: the contacts' onsets, in time order, increase
    on = played.contact_onset_angle_rad
    assert np.all(np.diff(on) > 0)
    np.testing.assert_allclose(np.sort(played.impact_angles_rad),
                               np.sort(np.mod(2 * np.pi - identified.impact_angles_rad, 2 * np.pi)), atol=1e-12)
    # a bounce train decays forward in time: in the played signal the loudest part of the longest episode
    # lies in its first half (played backwards, as before, it lay at its end)
    part = np.abs(s._cycle_tables["impact"])
    grid = played.crank_angle_rad
    k = int(np.argmax(played.impact_span_rad))
    a0, span = played.impact_angles_rad[k], played.impact_span_rad[k]
    rel = np.mod(grid - a0, 2 * np.pi)
    inside = rel <= span
    assert rel[inside][np.argmax(part[inside])] < 0.5 * span
    truth, _ = s.truth(int(2 / 244e-6), per_sample_limit=0)
    assert np.all(np.diff(truth["impact_t_s"]) > 0)


def test_a_visible_slide_without_contact_is_a_transient_not_an_impact():
    # identified rig, 277 rpm, 0.5 mm: the journal pressed against the sleeve slides and the joint force swings
    # round within ~1 ms near psi = 48 deg: the recorded acceleration stands out by more than the threshold, no
    # contact begins there. The truth lists it apart (transient_*), neither an impact nor hidden.
    from labrig.drivers.simulator import RigSignals, SimConfig
    from labrig.rig import Conditions

    c = R.in_rotation_sense(R.identified_cycle(277.0, 0.5, "steel-5mm"))
    thr = c.params["impact_visibility_threshold_m_s2"]
    assert c.transient_angles_rad.size == 1 and c.transient_excess_m_s2[0] >= thr
    a, span = c.transient_angles_rad[0], c.transient_span_rad[0]
    assert 40.0 < np.degrees(a) < 55.0
    on = c.contact_onset_angle_rad
    assert not np.any((on >= a - 0.02) & (on <= a + span))                 # no contact begins in it
    assert np.all(np.abs(c.impact_angles_rad - a) > span)                  # and it is no impact
    truth, _ = RigSignals(SimConfig(conditions=Conditions(277.0, 0.5, "steel-5mm"), model="identified",
                                    realism=False)).truth(int(2.0 / 244e-6), per_sample_limit=1)
    assert truth["transient_t_s"].size >= 8 and truth["impact_t_s"].size >= 8
    assert np.allclose(np.mod(truth["transient_crank_angle_deg"], 360), np.degrees(a), atol=0.5)
    # a cycle whose every excursion has a contact lists none (415 rpm, 1 mm: one train per revolution)
    assert R.identified_cycle(415.0, 1.0, "steel-5mm").transient_angles_rad.size == 0


def test_a_slide_below_the_visibility_rule_is_neutral_in_the_truth():
    # identified rig, aluminium-3mm, 415 rpm, 0.5 mm: the journal never leaves the wall; its slide near psi = 38 deg
    # records 0.92 x the visibility threshold — below the rule, so no transient, but far above the noise: the truth
    # lists it as sub-visible (docs/model.md §D13), and a detection on it is neither found nor false
    from labrig.analysis.pipeline.conditions import truth_neutral
    from labrig.analysis.signals.impact_clusters import score_impacts
    from labrig.drivers.simtruth import SUBVISIBLE_NOISE_MULTIPLE
    from labrig.drivers.simulator import RigSignals, SimConfig
    from labrig.rig import Conditions

    c = R.in_rotation_sense(R.identified_cycle(415.0, 0.5, "aluminium-3mm"))
    thr, floor = c.params["impact_visibility_threshold_m_s2"], c.params["subvisible_floor_m_s2"]
    assert c.impact_angles_rad.size == 0 and c.transient_angles_rad.size == 0 and c.contact_onset_angle_rad.size == 0
    assert floor == pytest.approx(R.SUBVISIBLE_EXCESS_FRACTION / R.VISIBLE_EXCESS_FRACTION * thr)
    assert c.subvisible_kind.tolist() == ["transient"]
    assert floor <= c.subvisible_excess_m_s2[0] < thr and 30.0 < np.degrees(c.subvisible_angles_rad[0]) < 45.0
    signals = RigSignals(SimConfig(conditions=Conditions(415.0, 0.5, "aluminium-3mm"), model="identified"))
    n = int(2.0 / 244e-6)
    truth, attrs = signals.truth(n, per_sample_limit=0)
    assert truth["impact_t_s"].size == 0 and truth["transient_t_s"].size == 0
    t, span = truth["subvisible_t_s"], truth["subvisible_span_s"]
    assert t.size >= 13 and np.allclose(np.diff(t), signals.revolution_period_s, rtol=0.05)   # one per revolution
    assert set(truth["subvisible_kind"]) == {b"transient"}
    assert np.all(truth["subvisible_size_m_s2"] >= SUBVISIBLE_NOISE_MULTIPLE * attrs["accel_noise_rms_m_s2"])
    assert attrs["units"]["subvisible_span_s"] == "s" and "§D13" in attrs["subvisible_definition"]
    # buried in noise (bound above the slide's size) it is no event a record can show: the truth leaves it out
    import labrig.drivers.simtruth as simtruth
    big = float(truth["subvisible_size_m_s2"].max()) / attrs["accel_noise_rms_m_s2"] + 1.0
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(simtruth, "SUBVISIBLE_NOISE_MULTIPLE", big)
        assert signals.truth(n, per_sample_limit=0)[0]["subvisible_t_s"].size == 0
    # detections within the slide's span fall on it (the detector's own, end to end: tests/test_sim_scores.py)
    det = t + 0.3 * span
    s = score_impacts(det, truth["impact_t_s"], neutral=truth_neutral(truth))
    assert (s["n_on_neutral"], s["precision"]) == (t.size, 1.0)
    assert score_impacts(det, truth["impact_t_s"])["precision"] == 0.0   # counted false without the neutral list
    # the pre-identification model lists none: its truth, and the detector's grid scored on it, are unchanged
    assert R.device_cycle(415.0, 0.5, "aluminium-3mm").subvisible_angles_rad.size == 0
