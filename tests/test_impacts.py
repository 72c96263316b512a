"""Impact detection on realistic synthetic follower accelerations with known impacts."""
from __future__ import annotations

import numpy as np
import pytest

from labrig.analysis.signals.cycles import FS, crank_angle, cycle_profile_at, resample_to_angle
from labrig.analysis.signals.impacts import ImpactParams, ImpactStream, annotate_impacts, detect_impacts, detect_impacts_chunked, estimate_noise
from labrig.analysis.signals.impact_clusters import circular_mean_deg, cluster_angles, compare_with_prediction, score_impacts, summarise_impacts, synthetic_acceleration

SPEEDS = (277.0, 415.0, 554.0)
# clearance 0.5 mm -> smaller impacts than 1 mm (thesis §5.1.3: ~250 vs ~400 m/s^2 at 277 rpm, scaling with speed)
CLEARANCE_AMPLITUDES = {0.5: (150.0, 500.0), 1.0: (300.0, 1500.0)}


@pytest.mark.parametrize("speed_rpm", SPEEDS)
@pytest.mark.parametrize("clearance_mm", (0.5, 1.0))
def test_detects_exactly_the_impacts(speed_rpm, clearance_mm):
    sig = synthetic_acceleration(30.0, speed_rpm, amplitude_range_m_s2=CLEARANCE_AMPLITUDES[clearance_mm],
                                 noise_rms_m_s2=8.0, seed=int(speed_rpm * 10 + clearance_mm * 2))
    crank = crank_angle(sig.accel_m_s2.size, sig.index_samples)
    table = detect_impacts(sig.accel_m_s2, crank=crank)
    score = score_impacts(table.t_s, sig.impact_t_s, tolerance_s=0.003)
    assert score["n_true"] > 200
    assert score["precision"] >= 0.99 and score["recall"] >= 0.99, score
    # the impact time is within ~1 ms of the burst onset (the first ringing maxima)
    assert score["mean_abs_dt_s"] < 0.001
    # crank angles of matched impacts agree with the true ones (index pulses quantised to one sample)
    d, t = score["pairs"][:, 0], score["pairs"][:, 1]
    err = (table.crank_angle_deg[d] - sig.impact_angle_deg[t] + 180) % 360 - 180
    deg_per_sample = speed_rpm * 6.0 / FS
    assert np.median(np.abs(err)) < 3 * deg_per_sample + 0.5
    # the reported raw peak is the |acceleration| maximum near the impact: at least the burst's sampled size
    assert np.all(table.peak_m_s2[d] >= 0.3 * sig.impact_amplitude_m_s2[t])
    assert np.all(table.peak_m_s2[d] <= sig.impact_amplitude_m_s2[t] + np.abs(sig.baseline_m_s2).max() + 60)


@pytest.mark.parametrize("speed_rpm", SPEEDS)
def test_ideal_joint_gives_no_impacts(speed_rpm):
    sig = synthetic_acceleration(60.0, speed_rpm, clearance=False, noise_rms_m_s2=6.0, seed=int(speed_rpm))
    table = detect_impacts(sig.accel_m_s2)
    n_rev = sig.index_samples.size
    assert n_rev > 250
    assert len(table) <= n_rev / 100  # target: <= 1 per 10 revolutions; expected 0


def test_heavy_tailed_noise_few_false_impacts():
    """Laplace noise (kurtosis 6): the MAD alone would underestimate its RMS by 27 % and set thresholds too low."""
    sig = synthetic_acceleration(60.0, 277.0, clearance=False, noise_rms_m_s2=0.0, seed=17)
    rng = np.random.default_rng(17)
    accel = sig.accel_m_s2 + rng.laplace(0.0, 6.0 / np.sqrt(2), sig.accel_m_s2.size)
    n_rev = sig.index_samples.size
    assert len(detect_impacts(accel)) <= n_rev / 20  # measured ~0.006 per revolution


def test_ideal_joint_large_baseline_no_impacts():
    """A strong smooth curve (5x the thesis value) still leaves no false impacts: the high-pass removes it."""
    sig = synthetic_acceleration(30.0, 554.0, clearance=False, noise_rms_m_s2=2.0, baseline_peak_277_m_s2=500.0, seed=3)
    assert np.abs(sig.baseline_m_s2).max() > 1500
    assert len(detect_impacts(sig.accel_m_s2)) == 0


def test_detector_can_fail_on_tiny_impacts():
    """Impacts buried in noise are not found: the score reflects it (guards against a vacuous scorer)."""
    sig = synthetic_acceleration(20.0, 415.0, amplitude_range_m_s2=(5.0, 10.0), noise_rms_m_s2=10.0, seed=9)
    table = detect_impacts(sig.accel_m_s2)
    assert score_impacts(table.t_s, sig.impact_t_s)["recall"] < 0.2


def test_speed_variation_ramp_and_fluctuation():
    """Speed ramps 277 -> ~440 rpm with 5 % fluctuation per revolution; impacts still found and angles right."""
    sig = synthetic_acceleration(40.0, 277.0, speed_ramp=0.6, speed_fluctuation=0.05, noise_rms_m_s2=5.0,
                                 amplitude_range_m_s2=(150.0, 800.0), seed=21)
    assert sig.speed_rpm.max() / sig.speed_rpm.min() > 1.5
    crank = crank_angle(sig.accel_m_s2.size, sig.index_samples, speed_rpm=sig.speed_rpm)
    table = detect_impacts(sig.accel_m_s2, crank=crank)
    score = score_impacts(table.t_s, sig.impact_t_s)
    assert score["precision"] >= 0.99 and score["recall"] >= 0.99
    summary = summarise_impacts(table)
    assert len(summary["clusters"]) == 2
    np.testing.assert_allclose(sorted(summary["cluster_angles_deg"]), [95.0, 250.0], atol=1.5)


def test_summary_impacts_per_revolution_and_cluster_angles():
    sig = synthetic_acceleration(30.0, 415.0, impact_angles_deg=(350.0, 170.0), angle_jitter_deg=3.0, seed=5,
                                 impact_probability=0.75)
    # speed-weighted angle: the 2 % speed fluctuation per revolution would bias a linear angle by ~2 deg
    crank = crank_angle(sig.accel_m_s2.size, sig.index_samples, speed_rpm=sig.speed_rpm)
    table = detect_impacts(sig.accel_m_s2, crank=crank)
    full = (table.revolution >= 0) & (table.revolution < crank.index_samples.size - 1)
    n_rev = crank.index_samples.size - 1
    summary = summarise_impacts(table.take(full), n_revolutions=n_rev)
    true_in = (sig.impact_t_s * FS >= crank.index_samples[0]) & (sig.impact_t_s * FS < crank.index_samples[-1])
    assert summary["impacts_per_revolution"] == pytest.approx(true_in.sum() / n_rev, abs=0.02)
    assert summary["impacts_per_revolution"] == pytest.approx(1.5, abs=0.15)
    # the cluster at 350 deg wraps around 0: a plain mean would give ~180. Impacts are placed at the burst
    # onset (ImpactParams.locate="onset"), within a sample (0.6 deg at 415 rpm) of the true instant; standard
    # error of the mean ~0.3 deg. (Placed at the first ringing maximum they lagged by ~0.9 deg.)
    np.testing.assert_allclose(sorted(summary["cluster_angles_deg"]), [170.0, 350.0], atol=0.8)
    counts = table.per_revolution_counts(np.arange(n_rev))
    assert counts.sum() == full.sum() and counts.max() <= 2
    assert summary["peak_m_s2"]["max"] >= summary["peak_m_s2"]["median"] > 0


def test_compare_with_prediction_offsets():
    rng = np.random.default_rng(0)
    angles = np.concatenate((rng.normal(100, 2, 200), rng.normal(358, 2, 150))) % 360
    df = compare_with_prediction(angles, [95.0, 5.0])
    np.testing.assert_allclose(df["offset_deg"], [5.0, -7.0], atol=0.6)
    assert list(df["cluster_n"]) == [200, 150]


def test_circular_mean_and_clusters():
    assert circular_mean_deg([350, 10]) == pytest.approx(0.0, abs=1e-9) or circular_mean_deg([350, 10]) == pytest.approx(360.0)
    centres, labels = cluster_angles(np.array([10, 12, 8, 200, 202, 198]))
    np.testing.assert_allclose(centres, [10, 200], atol=1e-6)
    assert list(labels) == [0, 0, 0, 1, 1, 1]


def test_robust_noise_estimate_ignores_impacts():
    sig = synthetic_acceleration(20.0, 554.0, noise_rms_m_s2=5.0, quantum_m_s2=0.0, seed=2)
    noise = estimate_noise(sig.accel_m_s2)
    # the high-pass (ImpactParams().highpass_hz, 700 Hz) keeps (1 - f_c/2049) of white noise power
    f_c = ImpactParams().highpass_hz
    assert noise == pytest.approx(5.0 * np.sqrt(1 - f_c / (FS / 2)), rel=0.1)
    assert np.std(sig.accel_m_s2) > 10 * noise  # a plain std would be useless
    # the detector's MAD constant is scipy's normal scale (robust_sigma was replaced by scipy's function)
    from scipy.stats import median_abs_deviation

    from labrig.analysis.signals.impacts import MAD_TO_SIGMA

    x = np.random.default_rng(1).normal(0, 3, 100_001)
    assert MAD_TO_SIGMA * np.median(np.abs(x - np.median(x))) == pytest.approx(
        median_abs_deviation(x, scale="normal"), rel=1e-15)
    assert median_abs_deviation(x, scale="normal") == pytest.approx(3, rel=0.02)


def test_baseline_subtraction_path_without_highpass():
    """Cycle-median baseline subtraction (no high-pass) also finds the impacts."""
    sig = synthetic_acceleration(30.0, 415.0, noise_rms_m_s2=4.0, seed=8)
    crank = crank_angle(sig.accel_m_s2.size, sig.index_samples)
    table_cyc = resample_to_angle(sig.accel_m_s2, crank, n_bins=900)
    baseline = cycle_profile_at(table_cyc.median, crank.angle_rad)
    params = ImpactParams(highpass_hz=None)
    table = detect_impacts(sig.accel_m_s2, crank=crank, baseline=baseline, params=params)
    score = score_impacts(table.t_s, sig.impact_t_s)
    assert score["precision"] >= 0.97 and score["recall"] >= 0.97, score
    # with the model baseline (the exact ideal-joint curve) as well
    table = detect_impacts(sig.accel_m_s2, baseline=sig.baseline_m_s2, params=params)
    score = score_impacts(table.t_s, sig.impact_t_s)
    assert score["precision"] >= 0.99 and score["recall"] >= 0.99, score


@pytest.mark.parametrize("chunk_size", (4_000, 37_123, 100_000))
def test_chunked_equals_in_memory(chunk_size):
    sig = synthetic_acceleration(40.0, 554.0, noise_rms_m_s2=6.0, seed=13)
    crank = crank_angle(sig.accel_m_s2.size, sig.index_samples)
    whole = detect_impacts(sig.accel_m_s2, crank=crank)
    chunked = detect_impacts_chunked(sig.accel_m_s2, chunk_size=chunk_size, crank=crank)
    assert len(whole) > 500
    np.testing.assert_array_equal(chunked.sample, whole.sample)
    np.testing.assert_array_equal(chunked.revolution, whole.revolution)
    np.testing.assert_allclose(chunked.peak_m_s2, whole.peak_m_s2, rtol=0, atol=0)
    np.testing.assert_allclose(chunked.prominence_m_s2, whole.prominence_m_s2, rtol=1e-9)
    np.testing.assert_allclose(chunked.crank_angle_deg, whole.crank_angle_deg, rtol=1e-12)
    assert chunked.noise_m_s2 == whole.noise_m_s2


def test_stream_with_offset_and_baseline_chunks():
    """ImpactStream with an absolute sample offset, baseline chunks and a fixed noise level."""
    offset = 1_000_000
    sig = synthetic_acceleration(20.0, 277.0, noise_rms_m_s2=3.0, seed=4, sample_offset=offset)
    params = ImpactParams(noise_m_s2=3.0, highpass_hz=200.0)
    whole = detect_impacts(sig.accel_m_s2, baseline=sig.baseline_m_s2, params=params, sample_offset=offset)
    stream = ImpactStream(params=params, sample_offset=offset)
    parts = []
    for i in range(0, sig.accel_m_s2.size, 9_999):
        parts.append(stream.push(sig.accel_m_s2[i:i + 9_999], sig.baseline_m_s2[i:i + 9_999]))
    parts.append(stream.finish())
    got = np.concatenate([p.sample for p in parts])
    np.testing.assert_array_equal(got, whole.sample)
    assert whole.sample.min() >= offset
    score = score_impacts(whole.t_s, sig.impact_t_s)
    assert score["recall"] >= 0.99 and score["precision"] >= 0.99
    # annotate afterwards with a crank angle that carries the same offset
    crank = crank_angle(sig.accel_m_s2.size, sig.index_samples, sample_offset=offset)
    ann = annotate_impacts(whole, crank)
    assert np.all(np.isfinite(ann.crank_angle_deg))


def test_score_impacts_matching():
    s = score_impacts([1.0, 2.0, 2.001, 5.0], [1.001, 2.0005, 3.0])
    assert s["matched"] == 2 and s["n_detected"] == 4 and s["n_true"] == 3
    assert s["precision"] == pytest.approx(0.5) and s["recall"] == pytest.approx(2 / 3)
    assert score_impacts([], [])["f1"] == 0.0 or score_impacts([], [])["recall"] == 1.0
    assert score_impacts([1.0], [1.0 + 0.004])["matched"] == 0


def test_records_and_frame():
    sig = synthetic_acceleration(5.0, 415.0, seed=1)
    table = detect_impacts(sig.accel_m_s2)
    rec = table.to_records()
    assert rec.shape == (len(table),) and "crank_angle_deg" in rec.dtype.names
    assert np.all(table.revolution == -1) and np.all(np.isnan(table.crank_angle_deg))


def test_acceleration_plot_with_impacts(tmp_path):
    import matplotlib.image as mpimg

    from labrig.analysis.plots import plot_acceleration

    sig = synthetic_acceleration(3.0, 415.0, seed=1)
    crank = crank_angle(sig.accel_m_s2.size, sig.index_samples)
    table = detect_impacts(sig.accel_m_s2, crank=crank)
    for x_axis in ("time", "crank_angle"):
        path = tmp_path / f"accel_{x_axis}.png"
        fig = plot_acceleration(sig.accel_m_s2, impacts=table, crank=crank, x_axis=x_axis,
                                predicted_angles_deg=[95.0, 250.0], path=path, dpi=80)
        ax = fig.axes[0]
        assert "m/s" in ax.get_ylabel() and ax.get_xlabel() in ("time (s)", "crank angle (deg)")
        assert path.stat().st_size > 5_000
        img = mpimg.imread(path)
        assert 300 < img.shape[0] < 2000 and 400 < img.shape[1] < 3000
    for ext in ("svg", "pdf"):
        path = tmp_path / f"accel.{ext}"
        plot_acceleration(sig.accel_m_s2, impacts=table, path=path)
        assert path.stat().st_size > 1_000


def _impacts_with_ripple(speed_rpm: float, seed: int):
    """Impacts (2-6 x the baseline peak (a decaying sinusoid peaks, sampled, at ~0.5-0.8 x its amplitude) 100 m/s^2 x (speed/277)^2) at 95/250 deg plus a
    deterministic once-per-revolution ringing ripple of 20-40 m/s^2 at 30/170 deg (journal stick-slip scale):
    real signal far above the noise (4 sigma ~ 12 m/s^2), but far below the rigid-body acceleration scale."""
    bp = 100.0 * (speed_rpm / 277.0) ** 2  # the synthetic baseline's peak (speed^2 scaling)
    sig = synthetic_acceleration(30.0, speed_rpm, noise_rms_m_s2=3.0, amplitude_range_m_s2=(2.0 * bp, 6.0 * bp),
                                 seed=seed)
    ripple = synthetic_acceleration(30.0, speed_rpm, impact_angles_deg=(30.0, 170.0), angle_jitter_deg=0.5,
                                    amplitude_range_m_s2=(20.0, 40.0), noise_rms_m_s2=0.0, quantum_m_s2=0.0,
                                    seed=seed + 1)
    accel = sig.accel_m_s2 + ripple.accel_m_s2 - ripple.baseline_m_s2  # same crank motion, same baseline shape
    return sig, ripple, accel


@pytest.mark.parametrize("speed_rpm", (277.0, 554.0))
def test_ideal_peak_scale_rejects_ripple_but_keeps_impacts(speed_rpm):
    sig, ripple, accel = _impacts_with_ripple(speed_rpm, seed=int(speed_rpm) + 40)
    ideal_peak = float(np.abs(sig.baseline_m_s2).max())  # the synthetic ideal-joint curve's own peak
    assert ripple.impact_t_s.size > 200
    # noise thresholds only (no model): the ripple bursts count as impacts too -> precision ~ 0.5
    plain = detect_impacts(accel)
    s_plain = score_impacts(plain.t_s, sig.impact_t_s)
    assert s_plain["recall"] >= 0.99 and s_plain["precision"] < 0.6, s_plain
    assert score_impacts(plain.t_s, ripple.impact_t_s)["recall"] >= 0.8  # most ripple bursts (measured 0.92 at 277 rpm)
    # with the ideal-joint scale and baseline (as the pipeline does): only the impacts
    params = ImpactParams(ideal_peak_m_s2=ideal_peak)
    table = detect_impacts(accel, baseline=sig.baseline_m_s2, params=params)
    score = score_impacts(table.t_s, sig.impact_t_s)
    assert score["precision"] >= 0.99 and score["recall"] >= 0.99, score
    assert np.all(table.excess_m_s2 >= params.min_excess_fraction * ideal_peak)
    # the excess measured on the raw residual is the burst's size (its amplitude, sampled)
    d, t = score["pairs"][:, 0], score["pairs"][:, 1]
    assert np.all(table.excess_m_s2[d] <= sig.impact_amplitude_m_s2[t] + 20.0)
    assert np.median(table.excess_m_s2[d] / sig.impact_amplitude_m_s2[t]) > 0.7
    # without a baseline the excess is read on the high-passed signal (fallback): same decision here (fast bursts)
    hp_only = detect_impacts(accel, params=params)
    assert score_impacts(hp_only.t_s, sig.impact_t_s)["precision"] >= 0.99
    # a scale far above the impacts removes them all: the test is not vacuous
    assert len(detect_impacts(accel, baseline=sig.baseline_m_s2,
                              params=ImpactParams(ideal_peak_m_s2=20.0 * ideal_peak))) == 0


def test_ideal_peak_chunked_equals_in_memory():
    sig, _, accel = _impacts_with_ripple(415.0, seed=77)
    params = ImpactParams(ideal_peak_m_s2=float(np.abs(sig.baseline_m_s2).max()))
    whole = detect_impacts(accel, baseline=sig.baseline_m_s2, params=params)
    chunked = detect_impacts_chunked(accel, chunk_size=23_456, baselines=sig.baseline_m_s2, params=params)
    assert len(whole) > 300
    np.testing.assert_array_equal(chunked.sample, whole.sample)
    np.testing.assert_allclose(chunked.excess_m_s2, whole.excess_m_s2, rtol=0, atol=1e-9)


def test_soft_impact_below_the_highpass_is_found_with_the_rigid_body_scale():
    """A slow excess (3 ms wide, 1.2 x the ideal peak) has almost no energy above the high-pass corner; with the
    ideal-joint baseline and scale it is an impact all the same, and nothing else is."""
    rng = np.random.default_rng(4)
    n = int(4 * FS)
    t = np.arange(n) / FS
    ideal_peak = 120.0
    baseline = ideal_peak * np.sin(2 * np.pi * 4.6 * t)  # a rigid-body curve (277 rpm crank frequency)
    times = np.arange(0.2, 3.8, 0.217)
    bumps = sum(1.2 * ideal_peak * np.exp(-0.5 * ((t - tc) / 0.0015) ** 2) for tc in times)
    ripple = 0.4 * ideal_peak * np.sin(2 * np.pi * 60 * t)  # slow model mismatch below the impact scale
    accel = baseline + bumps + ripple + 2.5 * rng.standard_normal(n)
    found = detect_impacts(accel, FS, baseline=baseline, params=ImpactParams(ideal_peak_m_s2=ideal_peak))
    score = score_impacts(found.t_s, times, tolerance_s=0.003)
    assert score["recall"] == 1.0 and score["precision"] == 1.0, score
    blind = detect_impacts(accel, FS, baseline=baseline)  # noise thresholds on the high-passed signal only
    assert score_impacts(blind.t_s, times, tolerance_s=0.003)["recall"] < 0.5 or \
        score_impacts(blind.t_s, times, tolerance_s=0.003)["precision"] < 0.5


# ---------------------------------------------------------------------------------------------- bounce trains
def _trains(seed: int, first: float, spacing_ms: tuple[float, float] = (2.0, 5.0), n: int = 40):
    """Noise (2 m/s^2) with ``n`` bounce trains of 5 contacts ``spacing_ms`` apart, amplitudes ``first`` x then
    1, 0.7, 0.5, 0.35 x 120 m/s^2, each contact ringing at 1.2 kHz (2 ms decay). Returns (signal, first onsets)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 2.0, int((1.0 + 0.9 * n) * FS))
    onsets = 0.5 + 0.9 * np.arange(n) + rng.uniform(0.0, 0.1, n)
    for t0 in onsets:  # trains (events)
        contacts = t0 + 1e-3 * np.cumsum(np.r_[0.0, rng.uniform(*spacing_ms, 4)])
        for c, amp in zip(contacts, 120.0 * np.array([first, 1.0, 0.7, 0.5, 0.35])):
            i = int(np.ceil(c * FS))
            dt = (i + np.arange(200)) / FS - c
            x[i:i + 200] += amp * np.exp(-dt / 0.002) * np.sin(2 * np.pi * 1200.0 * dt)
    return x, onsets


@pytest.mark.parametrize("first", (1.0, 0.35))
def test_a_bounce_train_is_one_impact_at_its_first_contact(first):
    x, onsets = _trains(3, first)
    score = score_impacts(detect_impacts(x).t_s, onsets, tolerance_s=0.003)
    assert score["precision"] == 1.0 and score["recall"] == 1.0, score
    assert score["mean_abs_dt_s"] < 0.001
    # without episodes (every burst the finder keeps, at its peak) the trains split and date late
    split = score_impacts(detect_impacts(x, params=ImpactParams(locate="peak")).t_s, onsets, tolerance_s=0.003)
    assert split["precision"] < 0.8


def test_impacts_apart_by_a_quiet_stretch_are_two():
    """Contacts 25-30 ms apart, the ringing in the noise for > 5 ms between them: every contact an impact."""
    x, onsets = _trains(4, 1.0, spacing_ms=(25.0, 30.0), n=10)
    table = detect_impacts(x)
    assert len(table) == 5 * onsets.size


@pytest.mark.parametrize("chunk_size", (997, 20_000))
def test_trains_chunked_equals_in_memory(chunk_size):
    x, _ = _trains(5, 0.35)
    whole = detect_impacts(x)
    parts = detect_impacts_chunked(x, chunk_size=chunk_size)
    assert np.array_equal(whole.sample, parts.sample) and np.array_equal(whole.peak_sample, parts.peak_sample)


# ----------------------------------------------------------------- exact rewrites of the detector's hot paths
def _group_episodes_walk(env, level, peaks, heights, quiet, max_span):
    """The episode grouping as first written: one Python step per burst (the reference for the vectorised one)."""
    from labrig.analysis.signals.impact_episodes import active_runs

    starts, ends = active_runs(env, level)
    run = np.searchsorted(starts, peaks, side="right") - 1
    outside = (run < 0) | (ends[np.maximum(run, 0)] < peaks) if starts.size else np.ones(peaks.size, bool)
    rep, start, first = [], [], []
    r_prev = -1
    for i in range(peaks.size):
        if outside[i]:
            rep.append(i)
            start.append(int(peaks[i]))
            first.append(i)
            r_prev = -1
            continue
        r = run[i]
        while r > max(r_prev, 0) and starts[r] - ends[r - 1] - 1 < quiet and peaks[i] - starts[r - 1] <= max_span:
            r -= 1
        if i and r == r_prev and peaks[i] - start[-1] <= max_span:
            if heights[i] > heights[rep[-1]]:
                rep[-1] = i
        else:
            rep.append(i)
            start.append(int(starts[r]))
            first.append(i)
        r_prev = int(run[i])
    return [np.asarray(v, dtype=np.int64) for v in (rep, start, first)]


@pytest.mark.parametrize("seed", range(6))
def test_group_episodes_equals_the_per_burst_walk(seed):
    """The vectorised grouping gives the per-burst walk's episodes exactly: on random activity with quiet
    stretches of every length, peaks inside and outside the stretches, ties and chains longer than max_span."""
    from labrig.analysis.signals.impact_episodes import group_episodes

    rng = np.random.default_rng(seed)
    for _ in range(150):
        n = int(rng.integers(20, 3000))
        env = rng.exponential(1.0, n) * (rng.random(n) < rng.uniform(0.2, 0.95))
        env = np.round(env, 1)  # ties among the heights
        level = rng.uniform(0.1, 1.5) if rng.random() < 0.7 else rng.uniform(0.1, 1.5, n)
        k = int(rng.integers(0, min(n, 200)))
        peaks = np.unique(rng.integers(0, n, k)).astype(np.int64)
        heights = env[peaks] if rng.random() < 0.7 else np.round(rng.uniform(0, 3, peaks.size), 1)
        quiet, max_span = int(rng.integers(1, 12)), int(rng.integers(5, 400))
        got = group_episodes(env, level, peaks, heights, quiet, max_span)
        want = _group_episodes_walk(env, level, peaks, heights, quiet, max_span)
        for g, w in zip(got, want):
            assert g.dtype == np.int64 and g.tolist() == w.tolist()


def test_loud_near_is_the_dilated_mask_where_it_is_read():
    """The noise floor's mask, evaluated at every step-th sample only, is the full-rate running maximum's."""
    from labrig.analysis.signals.impact_band import _dilate, _loud_near

    rng = np.random.default_rng(5)
    for _ in range(3000):
        n = int(rng.integers(1, 400))
        mag = rng.exponential(size=n) * (rng.random(n) < rng.random() ** 2)
        level = float(rng.choice([0.0, 0.5, 2.0, 5.0]))
        half, step = int(rng.integers(1, 40)), int(rng.integers(1, 40))
        want = _dilate(mag > level, half)[::step]
        assert _loud_near(mag, level, half, step).tolist() == want.tolist()


def test_median_is_numpys():
    from labrig.analysis.signals.impact_band import _median

    rng = np.random.default_rng(6)
    for n in (1, 2, 3, 4, 4096, 4099):
        x = rng.normal(size=n)
        assert _median(x.copy()) == np.median(x)
    x = rng.normal(size=11)
    x[4] = np.nan
    assert np.isnan(_median(x.copy())) and np.isnan(np.median(x))


def test_window_peaks_is_the_max_over_each_whole_window():
    """The reduceat form of the burst's max |a| is the max over every sample of each clipped window."""
    from labrig.analysis.signals.impact_episodes import window_peaks

    rng = np.random.default_rng(7)
    for _ in range(3000):
        n = int(rng.integers(1, 200))
        v = rng.normal(size=n)
        k = int(rng.integers(0, 20))
        onset = rng.integers(0, n, k)
        env_pk = None if rng.random() < 0.3 else np.minimum(onset + rng.integers(-3, 40, k), n - 1)
        w = int(rng.integers(0, 10))
        hi = onset if env_pk is None else np.maximum(env_pk, onset)
        want = [np.abs(v[max(a - w, 0):min(b + w, n - 1) + 1]).max() for a, b in zip(onset, hi)]
        assert window_peaks(v, onset, w, env_pk).tolist() == want
        assert window_peaks(np.abs(v), onset, w, env_pk, nonnegative=True).tolist() == want


def _greedy_pairs(det, tru, tol):
    """Greedy one-to-one matching as first written: every candidate pair in order of |dt|, one Python step each."""
    order_t = np.argsort(tru)
    ts = tru[order_t]
    pos = np.searchsorted(ts, det)
    cd = np.concatenate((np.arange(det.size), np.arange(det.size)))
    ct = np.concatenate((pos - 1, pos))
    ok = (ct >= 0) & (ct < tru.size)
    cd, ct = cd[ok], ct[ok]
    dt = np.abs(det[cd] - ts[ct])
    ok = dt <= tol
    cd, ct, dt = cd[ok], ct[ok], dt[ok]
    used_d, used_t, pairs = set(), set(), []
    for i in np.argsort(dt, kind="stable"):
        if cd[i] not in used_d and ct[i] not in used_t:
            used_d.add(cd[i])
            used_t.add(ct[i])
            pairs.append((int(cd[i]), int(order_t[ct[i]])))
    return pairs


def test_score_matching_equals_the_greedy_walk_over_every_pair():
    """Only the candidate pairs that share a detection or a true impact are walked; the pairs (and their order)
    are the full greedy walk's, on detections that double, miss and stray."""
    rng = np.random.default_rng(8)
    competing = 0
    for _ in range(2000):
        tru = rng.uniform(0, 0.2, int(rng.integers(0, 60)))
        hit = tru[rng.random(tru.size) < 0.8]
        det = np.concatenate((hit + rng.normal(0, 0.002, hit.size), rng.uniform(0, 0.2, int(rng.integers(0, 10)))))
        rng.shuffle(det)
        want = _greedy_pairs(det, tru, 0.003)
        got = score_impacts(det, tru, tolerance_s=0.003)
        assert [tuple(p) for p in got["pairs"].tolist()] == want and got["matched"] == len(want)
        competing += len(want) < min(det.size, tru.size)
    assert competing > 100  # the competing case is exercised
