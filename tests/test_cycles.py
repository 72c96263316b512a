"""Crank angle from index pulses, pulse repair, resampling onto a crank-angle grid."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labrig.analysis.signals.cycles import (
    FS,
    TWO_PI,
    clean_index_pulses,
    crank_angle,
    crank_angle_at,
    cycle_profile_at,
    per_revolution_reduce,
    resample_to_angle,
)
from labrig.analysis.signals.impact_clusters import synthetic_acceleration
from labrig.errors import AnalysisError


def test_constant_speed_linear_angle_exact():
    period = 600  # samples per revolution
    pulses = np.arange(250, 10_000, period)
    ca = crank_angle(10_000, pulses, index_angle_rad=0.5)
    n = np.arange(10_000)
    expected = 0.5 + TWO_PI * (n - 250) / period  # also before the first / after the last pulse
    np.testing.assert_allclose(ca.angle_rad, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ca.revolution, np.clip(np.floor((n - 250) / period), -1, pulses.size - 1))
    np.testing.assert_allclose(ca.speed_rpm_per_rev, 60 * FS / period)
    assert ca.missed_pulses == [] and ca.spurious_pulses == []
    np.testing.assert_allclose(ca.crank_angle_deg_at(pulses), np.degrees(0.5))


def test_speed_weighted_angle_beats_linear_under_fluctuation():
    sig = synthetic_acceleration(10.0, 277.0, speed_fluctuation=0.05, clearance=False, seed=1)
    n = sig.accel_m_s2.size
    true = sig.angle_rad
    lin = crank_angle(n, sig.index_samples)
    wtd = crank_angle(n, sig.index_samples, speed_rpm=sig.speed_rpm)
    # both are offset from the true angle by the pulse's sub-sample quantisation: compare modulo the offset
    k0 = int(np.ceil(true[0] / TWO_PI))
    ref = true - (TWO_PI * k0 + (true[sig.index_samples[0]] - TWO_PI * k0))
    inner = slice(sig.index_samples[0], sig.index_samples[-1])
    err_lin = np.abs(lin.angle_rad - ref)[inner].max()
    err_wtd = np.abs(wtd.angle_rad - ref)[inner].max()
    assert np.degrees(err_lin) > 3.0  # 5 % fluctuation: ~2 * 0.05 rad
    assert np.degrees(err_wtd) < 0.6  # <= ~1 sample of crank motion at 277 rpm (0.41 deg) + quantisation
    # extrapolation after the last pulse follows the speed
    tail = slice(sig.index_samples[-1], n)
    assert np.degrees(np.abs(wtd.angle_rad - ref)[tail].max()) < 0.6


def test_missed_and_spurious_pulses_repaired_and_reported():
    period = 885.3  # 277.78 rpm
    true = np.round(100 + period * np.arange(60)).astype(np.int64)
    recorded = np.delete(true, [10, 30, 31])  # one single and one double gap
    recorded = np.sort(np.concatenate((recorded, [true[20] + 7, true[45] - 300])))  # a doubled and a spurious pulse
    ca = crank_angle(int(true[-1] + 500), recorded)
    assert sorted(ca.spurious_pulses) == sorted([int(true[20] + 7), int(true[45] - 300)])
    assert len(ca.missed_pulses) == 3
    np.testing.assert_allclose(np.sort(ca.missed_pulses), true[[10, 30, 31]], atol=2)
    assert ca.index_samples.size == true.size
    np.testing.assert_allclose(ca.index_samples, true, atol=2)
    clean = crank_angle(int(true[-1] + 500), true)
    assert np.degrees(np.abs(ca.angle_rad - clean.angle_rad).max()) < 1.0


def test_doubled_pulse_before_true_one_drops_the_right_one():
    period = 1000
    true = np.arange(0, 30_000, period) + 500
    recorded = np.sort(np.concatenate((true, [true[12] - 40])))  # bounce just before the real edge
    cleaned, missed, spurious = clean_index_pulses(recorded)
    np.testing.assert_array_equal(cleaned, true)
    assert spurious == [int(true[12] - 40)] and missed == []


@settings(max_examples=40, deadline=None)
@given(
    period=st.floats(400, 1000),
    n_rev=st.integers(12, 60),
    drop=st.sets(st.integers(2, 9), max_size=2),
    extra_at=st.sets(st.integers(1, 10), max_size=2),
    extra_frac=st.floats(0.03, 0.3),
)
def test_pulse_cleaning_recovers_train(period, n_rev, drop, extra_at, extra_frac):
    true = np.round(50 + period * np.arange(n_rev)).astype(np.int64)
    drops = [d * 5 % (n_rev - 2) + 1 for d in drop]  # never the first or last pulse
    recorded = np.delete(true, sorted(set(drops)))
    # a spurious pulse right beside a missing one is ambiguous (it may *be* the late real pulse): keep apart
    extras = [int(true[e % (n_rev - 1)] + extra_frac * period) for e in extra_at
              if not {e % (n_rev - 1), e % (n_rev - 1) + 1} & set(drops)]
    recorded = np.concatenate((recorded, extras))
    cleaned, missed, spurious = clean_index_pulses(recorded)
    assert sorted(spurious) == sorted(set(extras) - set(true.tolist()))
    assert len(missed) == len(set(drops))
    assert cleaned.size == true.size
    np.testing.assert_allclose(cleaned, true, atol=1.5)


def test_chunked_crank_angle_equals_in_memory():
    sig = synthetic_acceleration(8.0, 554.0, clearance=False, seed=3)
    n = sig.accel_m_s2.size
    whole = crank_angle(n, sig.index_samples, index_angle_rad=0.2)
    for start in range(0, n, 7_001):
        stop = min(start + 7_001, n)
        part = crank_angle(stop - start, sig.index_samples, index_angle_rad=0.2, sample_offset=start)
        np.testing.assert_array_equal(part.angle_rad, whole.angle_rad[start:stop])
        np.testing.assert_array_equal(part.revolution, whole.revolution[start:stop])


def test_crank_angle_at_sparse_samples_equals_per_sample():
    sig = synthetic_acceleration(8.0, 415.0, clearance=False, seed=6)
    n = sig.accel_m_s2.size
    pulses = np.delete(sig.index_samples, 7)  # with a missed pulse, repaired by both
    whole = crank_angle(n, pulses, index_angle_rad=1.0)
    s = np.random.default_rng(1).integers(0, n, 500)
    ang, rev = crank_angle_at(s, pulses, index_angle_rad=1.0)
    np.testing.assert_array_equal(ang, whole.angle_rad[s])
    np.testing.assert_array_equal(rev, whole.revolution[s])


def test_speed_weighted_needs_matching_speed_and_pulses():
    with pytest.raises(AnalysisError):
        crank_angle(100, np.array([10, 50]), speed_rpm=np.ones(99))
    with pytest.raises(AnalysisError):
        crank_angle(100, np.array([10]))


def test_resample_to_angle_matches_analytic_and_spread():
    sig = synthetic_acceleration(6.0, 415.0, clearance=False, speed_fluctuation=0.03, seed=4)
    ca = crank_angle(sig.accel_m_s2.size, sig.index_samples, speed_rpm=sig.speed_rpm)
    rng = np.random.default_rng(0)
    offsets = rng.normal(0, 2.0, ca.index_samples.size + 2)
    smooth = np.cos(ca.angle_rad) + 0.5 * np.sin(3 * ca.angle_rad)
    x = smooth + offsets[ca.revolution + 1]  # a different constant in every revolution
    table = resample_to_angle(x, ca, n_bins=360)
    plain = resample_to_angle(smooth, ca, n_bins=360)
    assert table.matrix.shape == (ca.index_samples.size - 1, 360)
    np.testing.assert_array_equal(table.revolutions, np.arange(ca.index_samples.size - 1))
    grid = np.radians(table.angle_deg)
    shape = np.cos(grid) + 0.5 * np.sin(3 * grid)
    # linear interpolation error <= (0.61 deg per sample)^2 / 8 * max|f''| = 8e-5
    np.testing.assert_allclose(plain.matrix, np.broadcast_to(shape, plain.matrix.shape), atol=1e-4)
    np.testing.assert_allclose(plain.std, 0.0, atol=1e-4)
    # the offset step sits at the index pulse: the last grid point (within one sample of it) mixes two revolutions
    body = slice(0, 358)
    rev_off = offsets[table.revolutions + 1]
    np.testing.assert_allclose(table.matrix[:, body] - rev_off[:, None], plain.matrix[:, body], atol=1e-9)
    np.testing.assert_allclose(table.mean[body], shape[body] + rev_off.mean(), atol=1e-4)
    np.testing.assert_allclose(table.std[body], np.std(rev_off, ddof=1), rtol=1e-3)
    # the profile evaluated back at the samples reproduces the periodic part
    back = cycle_profile_at(table.median - np.median(offsets[table.revolutions + 1]), ca.angle_rad)
    assert np.abs(back - (x - offsets[ca.revolution + 1])).max() < 0.02


def test_per_revolution_reduce_matches_direct():
    rng = np.random.default_rng(5)
    pulses = np.cumsum(rng.integers(500, 700, 20)) + 123
    n = int(pulses[-1] + 300)
    ca = crank_angle(n, pulses, sample_offset=0)
    x = rng.normal(size=n)
    red = per_revolution_reduce(x, ca)
    for r in range(pulses.size - 1):  # reference: per-revolution loop (test only)
        seg = x[pulses[r]:pulses[r + 1]]
        assert red["max"][r] == seg.max() and red["min"][r] == seg.min()
        assert red["mean"][r] == pytest.approx(seg.mean())
        assert red["revolution"][r] == r and red["n"][r] == seg.size


def test_cycle_average_plot(tmp_path):
    import matplotlib.image as mpimg

    from labrig.analysis.plots import plot_cycle_average

    sig = synthetic_acceleration(5.0, 415.0, seed=2)
    ca = crank_angle(sig.accel_m_s2.size, sig.index_samples)
    table = resample_to_angle(sig.accel_m_s2, ca)
    path = tmp_path / "cycle.png"
    fig = plot_cycle_average(table, predicted_angles_deg=[95, 250], path=path, dpi=80)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "crank angle (deg)" and "m/s" in ax.get_ylabel()
    img = mpimg.imread(path)
    assert img.shape[0] == 400 and img.shape[1] == 800  # 10 x 5 in at 80 dpi
    assert img.std() > 0.01  # not blank


def test_speed_weighted_angle_extrapolates_head_and_tail_by_the_integrated_speed():
    """Before the first and after the last pulse of the samples the angle continues with the integrated speed
    (the head / tail found by binary search on the never-decreasing integral: the per-sample masks' values)."""
    rng = np.random.default_rng(4)
    speed = 400.0 + 30.0 * rng.random(3000)
    pulses = np.array([-500, 700, 1320, 1950, 2600, 3400])  # the first and last outside the samples
    ca = crank_angle(3000, pulses, speed_rpm=speed, sample_offset=0, clean=False)
    phi = np.concatenate(([0.0], np.cumsum(speed[:-1] * (2 * np.pi / 60.0) / FS)))
    inner = pulses[1:-1]
    k = np.arange(1, 5)
    want = np.interp(phi, phi[inner], 2 * np.pi * k)
    head, tail = phi < phi[inner[0]], phi > phi[inner[-1]]
    want[head] = 2 * np.pi - (phi[inner[0]] - phi[head])
    want[tail] = 2 * np.pi * 4 + (phi[tail] - phi[inner[-1]])
    np.testing.assert_allclose(ca.angle_rad, want, rtol=0, atol=1e-9)
    assert ca.revolution.tolist() == np.clip(np.floor(ca.angle_rad / (2 * np.pi) + 1e-9), -1, 5).astype(int).tolist()
    assert ca.revolution[0] == -1 and ca.revolution[-1] == 4  # a head reaching back more than a revolution
