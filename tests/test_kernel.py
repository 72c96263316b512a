"""The compiled analysis kernel (analysis/signals/_kernel.c) against the numpy / scipy code it replaces.

Every compiled loop must give bit for bit what its numpy / scipy path gives, on random signals, on quantised ones
(plateaus and equal heights, where the order of ties matters), at the edges and on real sessions; and the
analysis must not depend on the kernel or on its thread count. On a machine without a C compiler the kernel is
not built and these comparisons skip; in CI (``CI=true``, gcc installed by .ci/run) a missing kernel fails.
"""
from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from labrig.analysis.pipeline import PipelineParams, analyse_session
from labrig.analysis.pipeline.streaming import ImpactCollector, RevolutionAccumulator
from labrig.analysis.signals import kernel
from labrig.analysis.signals.cycles import FS, crank_angle
from labrig.analysis.signals.impact_band import _noise_from_hp, highpass, highpass_many
from labrig.analysis.signals.impact_params import IMPACT_COLUMNS, ImpactParams

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"

compiled_only = pytest.mark.skipif(kernel._k is None and os.environ.get("CI") != "true",
                                   reason="the compiled kernel is not built (no C compiler at install time)")


@pytest.fixture(autouse=True)
def _kernel_on(monkeypatch):
    """These tests compare the two paths: the compiled one on (also under LABRIG_NO_KERNEL=1) where built."""
    monkeypatch.setattr(kernel, "COMPILED", kernel._k is not None)


def test_the_kernel_is_built_in_ci():
    """.ci/run installs gcc before the README's install: there the kernel must have been built."""
    if os.environ.get("CI") != "true":
        pytest.skip("outside CI the kernel is optional")
    assert kernel._k is not None, "labrig.analysis.signals._kernel was not built although CI installs a C compiler"


def _signals(rng, n_trials=60):
    """Envelope-like signals: noise with bursts, some quantised to 0.5 (plateaus, equal peak heights)."""
    for trial in range(n_trials):
        n = int(rng.integers(3, 40_000))
        x = np.abs(rng.normal(0.0, 1.0, n)) * (1.0 + 30.0 * (rng.random(n) < 0.01))
        x = np.convolve(x, np.ones(4) / 4, mode="same")
        if trial % 3 == 0:
            x = np.round(x * 2.0) / 2.0
        yield trial, x


@compiled_only
def test_find_peaks_is_scipys():
    rng = np.random.default_rng(11)
    n_peaks = 0
    for trial, x in _signals(rng):
        height = np.where(np.arange(x.size) < x.size // 2, 2.0, 3.5) if trial % 2 else 2.5
        prominence = np.full(x.size, 1.0) if trial % 4 == 1 else 1.5
        kw = dict(height=height, prominence=prominence, distance=[None, 41, 7.5][trial % 3], wlen=83,
                  width=2.0 if trial % 5 == 0 else None, rel_height=0.5)
        got = kernel.find_peaks(x, compiled=True, **kw)
        want = signal.find_peaks(x, **kw)
        assert got[0].tolist() == want[0].tolist(), trial
        assert sorted(got[1]) == sorted(want[1])
        for key, values in want[1].items():
            assert np.array_equal(got[1][key], values), (trial, key)
        n_peaks += got[0].size
    assert n_peaks > 500  # the comparison saw peaks, not only empty results


@compiled_only
def test_find_peaks_rejects_what_scipy_rejects():
    x = np.arange(10.0)
    with pytest.raises(ValueError, match="distance"):
        kernel.find_peaks(x, height=1.0, distance=0.5, compiled=True)
    with pytest.raises(ValueError, match="size"):
        kernel.find_peaks(x, height=np.ones(3), compiled=True)


@compiled_only
@pytest.mark.parametrize("size", [2, 3, 5, 8])
def test_envelope_is_ndimages(size):
    rng = np.random.default_rng(size)
    for n in (1, 2, 3, size, size + 1, 1000, 33_333):
        hp = rng.normal(0.0, 3.0, n) * (1.0 + 50.0 * (rng.random(n) < 0.01))
        env, mag = kernel.envelope(hp, size, compiled=True)
        env_np, mag_np = kernel.envelope(hp, size, compiled=False)
        assert np.array_equal(env, env_np), (size, n)
        assert np.array_equal(mag, mag_np)


@compiled_only
def test_noise_floor_is_the_same(monkeypatch):
    rng = np.random.default_rng(8)
    p = ImpactParams()
    for trial in range(40):
        n = int(rng.integers(300, 70_000))
        hp = rng.laplace(0.0, 2.0, n) if trial % 2 else rng.normal(0.0, 2.0, n)
        hp[rng.random(n) < 0.02] *= 40.0
        assert _noise_from_hp(hp, 4098.36, p, compiled=True) == _noise_from_hp(hp, 4098.36, p, compiled=False)


@compiled_only
def test_highpass_is_the_scipy_path(monkeypatch):
    rng = np.random.default_rng(2)
    for n in (2, 3, 19, 20, 21, 200, 65_536, 71_003):
        x = rng.normal(0.0, 5.0, n) + np.cumsum(rng.normal(0.0, 1.0, n))
        got = highpass(x)
        monkeypatch.setattr(kernel, "COMPILED", False)
        want = highpass(x)
        monkeypatch.setattr(kernel, "COMPILED", True)
        assert np.array_equal(got, want), n


@compiled_only
def test_two_signals_filtered_together_are_each_filtered_alone(monkeypatch):
    """The paired recursion (two signals step by step) against scipy's sosfiltfilt of each: equal and unequal
    lengths (either one longer), the shortest signals, and an odd count (the last signal alone)."""
    rng = np.random.default_rng(12)
    sizes = [(65_572, 65_572), (65_572, 40_001), (300, 66_000), (2, 3), (21, 20), (5000, 5000, 7001)]
    for trial, lengths in enumerate(sizes):
        xs = [rng.normal(0.0, 5.0, n) + np.cumsum(rng.normal(0.0, 1.0, n)) for n in lengths]
        got = highpass_many(xs)
        monkeypatch.setattr(kernel, "COMPILED", False)
        want = [highpass(x) for x in xs]
        monkeypatch.setattr(kernel, "COMPILED", True)
        sos = signal.butter(4, 600.0, btype="highpass", fs=FS, output="sos")
        for g, w, x in zip(got, want, xs):
            assert np.array_equal(g, w), (trial, x.size)
            if x.size > 15:  # sosfiltfilt's own padding needs more samples (highpass shortens it)
                assert np.array_equal(w, signal.sosfiltfilt(sos, x)), (trial, x.size)
    # every filter order: 1-4 sections (the states in registers) and more (the general loop)
    for order in range(1, 11):
        p = ImpactParams(filter_order=order)
        xs = [rng.normal(0.0, 5.0, n) for n in (20_000, 12_345)]
        got = highpass_many(xs, FS, p)
        sos = signal.butter(order, 600.0, btype="highpass", fs=FS, output="sos")
        for g, x in zip(got, xs):
            assert np.array_equal(g, signal.sosfiltfilt(sos, x)), (order, x.size)


@compiled_only
def test_several_signals_interpolated_at_once_are_np_interp():
    """Each signal as np.interp gives it: points below, at and above the grid, exactly on grid points, NaN
    points and NaN values, decreasing stretches of points, 1 to 8 signals; a grid that is not strictly increasing
    or not finite goes to np.interp itself."""
    rng = np.random.default_rng(21)
    for trial in range(60):
        n = int(rng.integers(2, 3000))
        xp = np.cumsum(rng.uniform(1e-3, 1.0, n)) + rng.normal(0.0, 100.0)
        x = np.sort(rng.uniform(xp[0] - 5.0, xp[-1] + 5.0, int(rng.integers(1, 5000))))
        x[rng.random(x.size) < 0.05] = xp[rng.integers(0, n, 1)]  # exactly on grid points
        if trial % 3 == 0:
            x = x[::-1] if trial % 2 else rng.permutation(x)  # not increasing: the search starts over
        if trial % 5 == 0:
            x[rng.integers(0, x.size)] = np.nan
        fps = [rng.normal(0.0, 10.0, n) for _ in range(int(rng.integers(1, 9)))]
        if trial % 4 == 0:
            fps[0][rng.integers(0, n)] = np.nan
            fps[-1][rng.integers(0, n)] = np.inf
            k = int(rng.integers(0, n - 1))
            fps[-1][k:k + 2] = np.inf  # inf - inf: NaN both ways, then the equal values themselves
        got = kernel.interp_many(x, xp, fps)
        for g, fp in zip(got, fps):
            np.testing.assert_array_equal(g, np.interp(x, xp, fp), err_msg=str(trial))
            assert np.array_equal(np.signbit(g), np.signbit(np.interp(x, xp, fp))), trial
    xp, fp = np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0, 4.0])
    for x, f in ((0.5, fp), (np.array([0.5]), fp + 1j), (np.array([0.5]), fp.astype(object))):
        try:  # what np.interp gives or raises for a scalar point, complex or object values: the same
            want = np.interp(x, xp, f)
        except TypeError:
            with pytest.raises(TypeError):
                kernel.interp_many(x, xp, [f])
        else:
            got = kernel.interp_many(x, xp, (v for v in [f]))[0]
            assert type(got) is type(want) and np.array_equal(got, want)
    grid = np.array([0.0, 1.0, 1.0, 2.0])  # not strictly increasing: np.interp's own choice of interval
    for bad in (grid, np.array([0.0, np.nan, 2.0, 3.0])):
        x = np.linspace(-1.0, 4.0, 41)
        fp = np.array([0.0, 5.0, 7.0, 9.0])
        np.testing.assert_array_equal(kernel.interp_many(x, bad, [fp])[0], np.interp(x, bad, fp))


@compiled_only
def test_speed_weighted_crank_angle_is_the_numpy_path(monkeypatch):
    rng = np.random.default_rng(4)
    for trial in range(30):
        n = int(rng.integers(2_000, 60_000))
        period = rng.uniform(400, 900)
        pulses = np.round(np.cumsum(rng.uniform(0.97, 1.03, 200) * period) - rng.uniform(0, 3 * period)).astype(np.int64)
        offset = int(rng.integers(0, 500))
        inside = pulses[(pulses >= offset) & (pulses < offset + n)]
        if inside.size < 1:
            continue
        speed = 415.0 * (1.0 + 0.05 * np.sin(np.arange(n) / 700.0)) + rng.normal(0, 1.0, n)
        got = crank_angle(n, pulses, speed_rpm=speed, sample_offset=offset, clean=False)
        monkeypatch.setattr(kernel, "COMPILED", False)
        want = crank_angle(n, pulses, speed_rpm=speed, sample_offset=offset, clean=False)
        monkeypatch.setattr(kernel, "COMPILED", True)
        assert np.array_equal(got.angle_rad, want.angle_rad), trial
        assert np.array_equal(got.revolution, want.revolution), trial
        assert (got.revolution == -1).any() or offset >= pulses[0]  # the head before the first pulse was covered


@compiled_only
def test_window_maxima_are_the_numpy_ones(monkeypatch):
    from labrig.analysis.signals.impact_episodes import window_peaks

    rng = np.random.default_rng(9)
    for trial, x in _signals(rng, 80):
        idx = np.sort(rng.choice(x.size, size=min(x.size, 40), replace=False))
        env_pk = np.minimum(idx + rng.integers(0, 30, idx.size), x.size - 1)
        signed = x * np.where(rng.random(x.size) < 0.5, -1.0, 1.0)
        if trial % 7 == 0:
            signed[rng.integers(0, x.size)] = np.nan  # a NaN wins, as in np.maximum
        got = (window_peaks(signed, idx, 5, env_pk), window_peaks(x, idx, 0, None, nonnegative=True))
        monkeypatch.setattr(kernel, "COMPILED", False)
        want = (window_peaks(signed, idx, 5, env_pk), window_peaks(x, idx, 0, None, nonnegative=True))
        monkeypatch.setattr(kernel, "COMPILED", True)
        assert np.array_equal(got[0], want[0], equal_nan=True) and np.array_equal(got[1], want[1]), trial


@compiled_only
def test_episode_onsets_and_burst_peaks_are_the_numpy_ones(monkeypatch):
    from labrig.analysis.signals.impact_episodes import burst_peaks, episode_onsets

    rng = np.random.default_rng(12)
    n_checked = 0
    for trial, env in _signals(rng, 80):
        if env.size < 50:
            continue
        mag = env * rng.uniform(0.5, 2.0, env.size)
        k = int(rng.integers(1, 40))
        start = np.sort(rng.integers(0, env.size - 1, k))
        rep = np.minimum(start + rng.integers(0, 120, k), env.size - 1)
        height = rng.uniform(1.0, 3.0, k)
        level = np.maximum(height, rng.uniform(0.5, 4.0, k))
        lower = np.maximum(start - rng.integers(0, 20, k), 0)
        half = int(rng.integers(0, 5))
        args = (env, mag, start, rep, height, level, 0.5, half, lower)
        got = (episode_onsets(*args), burst_peaks(mag, start, rep, half))
        monkeypatch.setattr(kernel, "COMPILED", False)
        want = (episode_onsets(*args), burst_peaks(mag, start, rep, half))
        monkeypatch.setattr(kernel, "COMPILED", True)
        assert got[0].tolist() == want[0].tolist(), trial
        assert got[1].tolist() == want[1].tolist(), trial
        n_checked += k
    assert n_checked > 500


@pytest.mark.parametrize("compiled", [True, False])
def test_a_speed_that_is_not_positive_falls_back_to_the_linear_angle_or_raises(monkeypatch, compiled):
    from labrig.errors import AnalysisError

    if compiled and not kernel.COMPILED:
        pytest.skip("the compiled kernel is not built")
    monkeypatch.setattr(kernel, "COMPILED", compiled)
    pulses = np.arange(100, 10_000, 800)
    linear = crank_angle(9000, pulses, clean=False)
    for bad in (0.0, -3.0, np.nan):
        speed = np.full(9000, 415.0)
        speed[4321] = bad
        got = crank_angle(9000, pulses, speed_rpm=speed, clean=False, nonpositive="linear")
        assert not got.speed_weighted and np.array_equal(got.angle_rad, linear.angle_rad)
        if np.isnan(bad):  # as before: a NaN speed alone is not refused, its angles are NaN from there on
            with np.errstate(invalid="ignore"):  # the NaN's revolution number is cast from NaN
                assert np.isnan(crank_angle(9000, pulses, speed_rpm=speed, clean=False).angle_rad[-1])
        else:
            with pytest.raises(AnalysisError, match="positive"):
                crank_angle(9000, pulses, speed_rpm=speed, clean=False)
    assert crank_angle(9000, pulses, speed_rpm=np.full(9000, 415.0), clean=False).speed_weighted


@compiled_only
def test_episode_grouping_is_the_numpy_one(monkeypatch):
    from labrig.analysis.signals.impact_episodes import group_episodes

    rng = np.random.default_rng(13)
    n_peaks = n_chained = 0
    for trial, env in _signals(rng, 120):
        level = 1.2 if trial % 2 else np.where(np.arange(env.size) % 5000 < 2500, 1.0, 1.6)
        peaks = np.unique(rng.integers(0, env.size, int(rng.integers(0, 80))))
        heights = env[peaks] if trial % 3 else np.round(env[peaks])  # equal heights: the first is the representative
        quiet, max_span = int(rng.integers(1, 30)), int(rng.integers(5, 400))
        got = group_episodes(env, level, peaks, heights, quiet, max_span)
        monkeypatch.setattr(kernel, "COMPILED", False)
        want = group_episodes(env, level, peaks, heights, quiet, max_span)
        monkeypatch.setattr(kernel, "COMPILED", True)
        for a, b in zip(got, want):
            assert a.tolist() == b.tolist(), trial
        n_peaks += peaks.size
        n_chained += int(got[2].size < peaks.size)  # some bursts were grouped into one episode
    assert n_peaks > 2000 and n_chained > 10


def _digest(res) -> tuple:
    tables = tuple(np.ascontiguousarray(getattr(t, c)).tobytes() for t in (res.impacts, res.transients)
                   for c in IMPACT_COLUMNS)
    return json.dumps(res.as_dict(), sort_keys=True, default=str), tables, res.revolutions_accel.tobytes()


@pytest.fixture(scope="module")
def lossy_session(tmp_path_factory):
    """40 s of the realistic simulated rig at 554 rpm with 2 % of the frames lost (gaps) and index-pulse faults."""
    from labrig.acquisition import acquire
    from labrig.analysis.signals.cycles import FS

    from sim_scoring import corrupt_for_frame_loss

    path = tmp_path_factory.mktemp("kernel") / "lossy.h5"
    acquire(simulate=True, rate="max", n_samples=int(40 * FS), speed_rpm=554, clearance_mm=1.0, coupler="aluminium-3mm",
            output=path, seed=3, sim_options={"corrupt": corrupt_for_frame_loss(0.02), "pulse_faults": 0.02})
    return path


@compiled_only
@pytest.mark.parametrize("mode", ["every channel", "impacts only"])
def test_the_analysis_does_not_depend_on_the_kernel_or_the_threads(monkeypatch, lossy_session, mode):
    """The whole pass: compiled on 2 threads against numpy / scipy on the calling thread, on a session with gaps
    and repaired index pulses, in 2**14-sample chunks (many chunk and segment boundaries)."""
    params = PipelineParams(model_comparison=False) if mode == "every channel" else \
        PipelineParams(model_comparison=False, impacts_only=True, cycle_profiles=False)
    fast = _digest(analyse_session(lossy_session, params=params, threads=2, chunk_samples=1 << 14))
    monkeypatch.setattr(kernel, "COMPILED", False)
    plain = _digest(analyse_session(lossy_session, params=params, threads=1, chunk_samples=1 << 14))
    assert fast[0] == plain[0]
    assert fast[1] == plain[1] and fast[2] == plain[2]
    summary = json.loads(fast[0])
    assert summary["impact_summary"]["n_impacts"] > 300 and summary["quality"]["n_gaps"] > 20, summary["quality"]


@pytest.mark.parametrize("slow", ["detector", "reductions"])
def test_impacts_are_dated_as_in_one_thread_whichever_thread_lags(monkeypatch, lossy_session, slow):
    """The detector runs up to a chunk ahead of the revolution reductions, or behind them: slowed on purpose
    (a sleep per chunk on one side), each order happens, and the impacts are dated as on one thread."""
    params = PipelineParams(model_comparison=False, impacts_only=True, cycle_profiles=False)
    plain = _digest(analyse_session(lossy_session, params=params, threads=1, chunk_samples=1 << 14))
    events, lock = [], threading.Lock()
    detect, append = ImpactCollector.detect, RevolutionAccumulator.append

    def slow_detect(self, *args):
        if slow == "detector":
            time.sleep(0.010)
        out = detect(self, *args)
        with lock:
            events.append("searched")
        return out

    def slow_append(self, *args):
        if slow == "reductions":
            time.sleep(0.010)
        with lock:
            events.append("reduced")
        return append(self, *args)

    monkeypatch.setattr(ImpactCollector, "detect", slow_detect)
    monkeypatch.setattr(RevolutionAccumulator, "append", slow_append)
    lagged = _digest(analyse_session(lossy_session, params=params, threads=2, chunk_samples=1 << 14))
    assert lagged == plain
    # the lagging side fell behind: the reductions two chunks ahead of a slow detector (one waits in its queue),
    # a fast detector done with a chunk while its reduction still ran
    lead = np.cumsum([1 if e == ("reduced" if slow == "detector" else "searched") else -1 for e in events])
    assert lead.max() >= (2 if slow == "detector" else 1), events[:20]


def test_an_impact_is_dated_with_the_mark_of_its_own_search(monkeypatch, lossy_session):
    """Two searches finished when the older one's impacts are dated: each search before one that emits a
    segment's impacts is slowed, the emitting one is not, and a slow reduction lets both finish. The crank
    buffers kept for the newer one's impacts must follow the mark the detector had when it emitted the older
    ones, not its mark now (which would forget buffers the newer impacts need: that version fails here)."""
    chunk = 1 << 13
    params = PipelineParams(model_comparison=False, impacts_only=True, cycle_profiles=False)
    plain = _digest(analyse_session(lossy_session, params=params, threads=1, chunk_samples=chunk))
    lock = threading.Lock()
    state = {"pushed": 0, "finished": 0, "dated": 0, "slowed": 0, "two_finished": 0}
    detect, append, date = ImpactCollector.detect, RevolutionAccumulator.append, ImpactCollector.date

    def next_one_emits(stream) -> bool:
        """The next push (``chunk`` more samples) completes a segment and its right context."""
        core_hi = (stream.emitted_up_to // stream.segment + 1) * stream.segment
        return core_hi + stream.overlap <= state["pushed"] + chunk

    def uneven_detect(self, accel, *args):
        out = detect(self, accel, *args)
        state["pushed"] += accel.size  # one detector thread: pushes in order
        if next_one_emits(self.stream):
            state["slowed"] += 1
            time.sleep(0.020)  # this one finishes late, the emitting one right after it
        with lock:
            state["finished"] += 1
        return out

    def slow_append(self, *args):
        time.sleep(0.015)
        return append(self, *args)

    def counted_date(self, *args):
        with lock:
            state["two_finished"] += state["finished"] - state["dated"] >= 2
            state["dated"] += 1
        return date(self, *args)

    monkeypatch.setattr(ImpactCollector, "detect", uneven_detect)
    monkeypatch.setattr(RevolutionAccumulator, "append", slow_append)
    monkeypatch.setattr(ImpactCollector, "date", counted_date)
    assert _digest(analyse_session(lossy_session, params=params, threads=2, chunk_samples=chunk)) == plain
    assert state["slowed"] >= 2 and state["two_finished"] >= 2, state


def test_a_failed_pass_searches_no_queued_chunk(monkeypatch, lossy_session):
    """A failure in the reductions ends the pass: the chunk queued for the detector is not searched after it
    (slow searches keep one queued), and no thread is left."""
    calls = {"detect": 0, "append": 0}
    detect, append = ImpactCollector.detect, RevolutionAccumulator.append

    def slow_detect(self, *args):
        calls["detect"] += 1
        time.sleep(0.050)
        return detect(self, *args)

    def failing_append(self, *args):
        calls["append"] += 1
        if calls["append"] == 3:
            raise RuntimeError("reduction failed")
        return append(self, *args)

    monkeypatch.setattr(ImpactCollector, "detect", slow_detect)
    monkeypatch.setattr(RevolutionAccumulator, "append", failing_append)
    before = threading.active_count()
    with pytest.raises(RuntimeError, match="reduction failed"):
        analyse_session(lossy_session, params=PipelineParams(model_comparison=False, impacts_only=True,
                                                             cycle_profiles=False), threads=2, chunk_samples=1 << 13)
    assert calls["detect"] == 2, calls  # chunks 1 and 2; chunk 3's search was cancelled in the queue
    assert threading.active_count() == before


def test_threads_must_be_positive():
    from labrig.errors import UsageError

    with pytest.raises(UsageError, match="threads"):
        analyse_session(SAMPLE / "sim_277rpm_1mm_steel-5mm.h5", threads=0)
