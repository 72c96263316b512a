"""The impact detector scored on a corpus it did not make: tests/independent_signals.py (its own crank motion,
smooth curve, multi-mode impact ringing, hum, drift, noise) recorded through labrig's session writer and
re-acquired through the wire protocol with a link that loses 0-3 % of the frames.

Default run: a representative subset (one session per speed, both clearances, one and two impacts per
revolution, every fault level, ideal joints), and bounce trains (every impact 2-8 contacts 2-5 ms apart,
dated at the first: test_corpus_trains_*). The whole grid (36 sessions) is test_corpus_grid (slow);
benchmarks/score_corpus.py writes the tables and the figure of docs/analysis.md from the same code.
"""
from __future__ import annotations

import numpy as np
import pytest

import independent_signals as ind
from labrig.analysis.pipeline import PipelineParams, analyse_session
from labrig.session import open_session

PARAMS = PipelineParams(model_comparison=False, cycle_profiles=False)
SIZES = {1.0: 200.0, 0.5: 120.0}  # first impact (m/s^2): fixed, whatever the speed (the hard case of issue 11)


def _session(tmp_path, speed, clearance, n_impacts, frame_loss, noise, seed, duration_s=10.0, **kw):
    angles = (95.0, 250.0)[:n_impacts]
    corpus = ind.generate(duration_s, speed, impact_angles_deg=angles, impact_size_m_s2=SIZES.get(clearance, 0.0),
                          second_ratio=0.3, noise_rms_m_s2=noise, seed=seed, **kw)
    clean = ind.write_session(corpus, tmp_path / f"c_{speed}_{clearance}_{n_impacts}_{frame_loss}_{seed}.h5",
                              clearance_mm=clearance)
    if frame_loss == 0:
        return corpus, clean
    return corpus, ind.reacquire(clean, tmp_path / f"w_{speed}_{clearance}_{n_impacts}_{frame_loss}_{seed}.h5",
                                 frame_loss=frame_loss, seed=seed)


def _check(corpus, path, frame_loss):
    a = analyse_session(path, params=PARAMS)
    sc = ind.score(a, corpus)
    assert sc["n_true_big"] > 30
    shown = {k: v for k, v in sc.items() if k not in ("matched_true", "sizes")}
    if corpus.info.get("train"):
        # a train is dated at its first contact, which can be a graze hidden in the noise while the train is
        # >= 10 x it: recall over the trains whose first contact is >= 10 x the noise; a detection at a later
        # contact of a train whose first one is hidden is a late dating, not a false impact (the strict
        # numbers are in docs/analysis.md, "Bounce trains")
        assert sc["precision_late_ok"] >= 0.95 and sc["recall_onset_visible"] >= 0.95, shown
    else:
        assert sc["precision"] >= 0.95 and sc["recall"] >= 0.95, shown
    assert sc["revolutions_kept"] <= 1.0
    q = a.quality
    if frame_loss:
        with open_session(path) as s:
            lost = s.gaps[:, 1].sum() / s.n_samples
        assert 0.4 * frame_loss < lost < 2.0 * frame_loss  # the link really lost about that share
        assert q["revolutions_kept"] >= 0.95 * q["revolutions_seen"], q
        assert sc["revolutions_kept"] >= 0.95, sc["revolutions_kept"]  # against the record's true revolutions
    # a cluster at the true angle of every impact of the revolution whose sizes are >= 10 x the noise, and
    # every cluster at a true angle: within 1.5 deg plus what the time lag of the DAQ's causal anti-alias
    # filter (0.45 ms) and an onset read up to 2 samples late at low SNR make at this speed
    centres = np.array([c["angle_deg"] for c in a.impact_summary["clusters"]])
    lag_deg = 6.0 * corpus.speed_rpm * (0.00045 + 2 / ind.FS)
    true_angles = np.asarray(corpus.info["impact_angles_deg"])
    for order, angle in enumerate(true_angles):
        if np.median(corpus.impact_size_m_s2[corpus.impact_order == order]) >= 10 * corpus.noise_rms_m_s2:
            assert np.min(np.abs(centres - angle)) <= 1.5 + lag_deg, (angle, centres)
    # (a cluster of small trains holds the ones whose first contact is hidden in the noise, dated at a later
    # contact: up to one contact spacing late)
    late_deg = 6.0 * corpus.speed_rpm * ind.TRAIN_SPACING_S[1] if corpus.info.get("train") else 0.0
    off = centres[:, None] - true_angles[None, :]  # cluster - true angle (deg)
    near = (off >= -(1.5 + lag_deg)) & (off <= 1.5 + lag_deg + late_deg)
    assert centres.size and near.any(axis=1).all(), (centres, true_angles)
    return a, sc


@pytest.mark.parametrize("speed,clearance,n_impacts,frame_loss,noise", [
    (277, 1.0, 2, 0.0, 2.0),
    (415, 0.5, 2, 0.03, 5.0),
    (554, 1.0, 2, 0.01, 10.0),
    (554, 0.5, 1, 0.03, 0.5),
])
def test_corpus_subset(tmp_path, speed, clearance, n_impacts, frame_loss, noise):
    corpus, path = _session(tmp_path, speed, clearance, n_impacts, frame_loss, noise, seed=speed + n_impacts)
    a, sc = _check(corpus, path, frame_loss)
    if n_impacts == 2:  # the second impact (0.3 x the first) is reported with its own rate and size
        second, first = sorted(a.impact_summary["clusters"], key=lambda c: c["size_median_m_s2"])
        assert second["size_median_m_s2"] / first["size_median_m_s2"] == pytest.approx(0.3, abs=0.08)
        assert first["per_revolution"] == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("speed,frame_loss,noise", [(277, 0.0, 10.0), (554, 0.03, 5.0)])
def test_corpus_ideal_joints_few_false_impacts(tmp_path, speed, frame_loss, noise):
    corpus, path = _session(tmp_path, speed, 0.0, 0, frame_loss, noise, seed=11, duration_s=20.0)
    a = analyse_session(path, params=PARAMS)
    assert a.crank["n_revolutions"] > 80
    assert len(a.impacts) <= a.crank["n_revolutions"] / 10
    assert corpus.impact_t_s.size == 0


def test_detector_fails_on_impacts_in_the_noise(tmp_path):
    """Impacts at 2-3 x the noise are mostly missed: the scorer can fail (not vacuous)."""
    corpus = ind.generate(10.0, 415.0, impact_angles_deg=(95.0,), size_range_m_s2=(10.0, 15.0), noise_rms_m_s2=5.0,
                          seed=5)
    path = ind.write_session(corpus, tmp_path / "weak.h5")
    sc = ind.score(analyse_session(path, params=PARAMS), corpus, min_size_over_noise=0.0)
    assert sc["recall"] < 0.5


def test_corpus_shares_no_code_with_the_simulator_or_analysis():
    import ast
    from pathlib import Path

    tree = ast.parse(Path(ind.__file__).read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert not any(m.startswith("labrig.analysis") or "simulator" in m or "_simkernel" in m for m in imported), imported


# bounce trains: one impact per train, dated at its first contact (tests/independent_signals.py, "Bounce trains")
TRAIN_CASES = [(277, 1.0, 2, 0.0, 2.0), (415, 1.0, 1, 0.01, 2.0), (277, 0.5, 1, 0.0, 0.5), (554, 0.5, 1, 0.03, 0.5)]


@pytest.mark.parametrize("speed,clearance,n_impacts,frame_loss,noise", TRAIN_CASES)
def test_corpus_trains_one_impact_per_train(tmp_path, speed, clearance, n_impacts, frame_loss, noise):
    corpus, path = _session(tmp_path, speed, clearance, n_impacts, frame_loss, noise, seed=speed + n_impacts,
                            train=(2, 8))
    _, sc = _check(corpus, path, frame_loss)
    assert sc["precision"] >= 0.95 and sc["recall"] >= 0.95  # at these noise levels the strict score holds too


def test_corpus_trains_fail_with_the_former_dating(tmp_path):
    """The scorer can fail on trains: with one burst per refractory and no episodes (``locate="peak"``), a
    train is split into several detections dated at its largest contacts."""
    from dataclasses import replace

    corpus, path = _session(tmp_path, 277, 1.0, 2, 0.0, 2.0, seed=279, train=(2, 8))
    a = analyse_session(path, params=replace(PARAMS, impacts=replace(PARAMS.impacts, locate="peak")))
    sc = ind.score(a, corpus)
    assert sc["precision"] < 0.8


GRID = [(s, c, k, f) for s in (277, 415, 554) for c in (0.5, 1.0) for k in (1, 2) for f in (0.0, 0.01, 0.03)]


@pytest.mark.slow
@pytest.mark.parametrize("speed,clearance,n_impacts,frame_loss", GRID)
def test_corpus_grid(tmp_path, speed, clearance, n_impacts, frame_loss):
    noise = (0.5, 2.0, 5.0, 10.0)[(speed // 100 + n_impacts + int(frame_loss * 100)) % 4]
    corpus, path = _session(tmp_path, speed, clearance, n_impacts, frame_loss, noise, seed=7, duration_s=20.0)
    _check(corpus, path, frame_loss)


@pytest.mark.slow
@pytest.mark.parametrize("speed,clearance,n_impacts,frame_loss", GRID)
def test_corpus_trains_grid(tmp_path, speed, clearance, n_impacts, frame_loss):
    noise = (0.5, 2.0, 5.0, 10.0)[(speed // 100 + n_impacts + int(frame_loss * 100)) % 4]
    corpus, path = _session(tmp_path, speed, clearance, n_impacts, frame_loss, noise, seed=7, duration_s=20.0,
                            train=(2, 8))
    _check(corpus, path, frame_loss)
