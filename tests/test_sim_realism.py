"""The simulated rig's realism (drivers/simulator.py, docs/drivers.md "Realism"): each effect is there by default,
measurable in the counts, switchable on its own and all at once, and a pure function of seed and sample index."""
from __future__ import annotations

import numpy as np
import pytest

from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.errors import UsageError
from labrig.rig import Conditions

FS = 1 / 244e-6
OFF = dict(mount=0, hum=0, drift=0, spread=0, jitter=0, wobble=0, pulse_faults=0, adc_noise=0)


def _sig(**kw):
    return RigSignals(SimConfig(conditions=Conditions(415, 1.0), seed=4, **kw))


def _accel(sig, n, first=0):
    return sig.accelerometer.to_physical(sig.counts(first, n)[:, 0])


def test_all_effects_off_equals_realism_off():
    n = 20_000
    np.testing.assert_array_equal(_sig(**OFF).counts(0, n), _sig(realism=False).counts(0, n))
    assert not np.array_equal(_sig().counts(0, n), _sig(realism=False).counts(0, n))


def test_hum_is_mains_and_harmonics_on_the_accelerometer():
    n = 1 << 16
    d = _accel(_sig(hum=3.0), n) - _accel(_sig(hum=0.0), n)
    t = np.arange(n) / FS
    at = {}
    for h in (1, 2, 3):  # least-squares amplitude at each harmonic
        basis = np.column_stack([np.sin(2 * np.pi * 50.0 * h * t), np.cos(2 * np.pi * 50.0 * h * t)])
        at[h] = float(np.hypot(*np.linalg.lstsq(basis, d, rcond=None)[0]))
    assert at[1] == pytest.approx(3.0, rel=0.05)
    assert at[3] == pytest.approx(1.5, rel=0.1) and at[2] == pytest.approx(0.9, rel=0.1)


def test_drift_is_slow_and_of_the_stated_size():
    n = int(120 * FS)
    d = _accel(_sig(drift=5.0, hum=0), n) - _accel(_sig(drift=0.0, hum=0), n)
    slow = d[:d.size // 4096 * 4096].reshape(-1, 4096).mean(axis=1)  # 1 s means: the drift, not the quantisation
    assert 2.0 < np.ptp(slow) <= 2 * 5.0 * 1.7
    assert np.abs(np.diff(slow)).max() < 0.8  # slow: < 0.8 m/s² per second (47 s and 293 s periods)


def test_drive_speed_fluctuation_moves_the_index_pulses_and_the_tach():
    n = int(60 * FS)
    steady, wobbly = _sig(wobble=0.0, pulse_faults=0), _sig(wobble=0.03, pulse_faults=0)
    per = []
    for sig in (steady, wobbly):
        pulses = np.flatnonzero(np.diff(sig.counts(0, n)[:, 4].astype(int)) > 0)
        per.append(60 * FS / np.diff(pulses))
    assert np.ptp(per[0]) < 2.0  # the flywheel's own fluctuation is within a revolution; sampling jitter only
    assert np.ptp(per[1]) > 0.04 * 415  # ±3 % peak of slow components (0.13 and 1.7 Hz)
    tach = [s.physical(0, n)["tach"] for s in (steady, wobbly)]
    assert tach[1].max() / tach[0].max() - 1 == pytest.approx(0.03, abs=0.01)


def test_missed_and_doubled_index_pulses():
    n = int(200 * FS)  # ~1380 revolutions
    clean = _sig(pulse_faults=0).counts(0, n)[:, 4]
    faulty = _sig(pulse_faults=0.02).counts(0, n)[:, 4]
    rises = [np.flatnonzero(np.diff(c.astype(int)) > 0) for c in (clean, faulty)]
    iv = np.diff(rises[1]) / np.median(np.diff(rises[0]))
    missed = int(np.sum(np.abs(iv - 2) < 0.1))
    doubled = rises[1].size - rises[0].size + missed
    assert 10 <= missed <= 50 and 10 <= doubled <= 60, (missed, doubled)  # 2 % of 1380 revolutions each
    short = iv[iv < 0.95]  # a spurious pulse splits its revolution at 15-85 % of the way round
    assert short.size >= 2 * doubled - 4 and short.min() > 0.14 and short.max() < 0.86


def test_impact_spread_in_size_and_angle_and_truth_keeps_every_impact():
    n = int(30 * FS)
    even, spread = _sig(spread=0, jitter=0), _sig(spread=0.3, jitter=2.0)
    te, _ = even.truth(n, per_sample_limit=0)
    ts, _ = spread.truth(n, per_sample_limit=0)
    assert ts["impact_t_s"].size == te["impact_t_s"].size  # the spread moves and scales impacts, never drops one
    assert np.std(np.log(ts["impact_size_m_s2"] / te["impact_size_m_s2"])) == pytest.approx(0.3, rel=0.2)
    da = (ts["impact_crank_angle_deg"] - te["impact_crank_angle_deg"] + 180) % 360 - 180
    assert np.std(da) == pytest.approx(2.0, rel=0.25)
    # the recorded burst moves with the truth: its largest sample follows the jittered time
    acc = spread.physical(0, n)["accel"] - spread.physical(0, n)["accel"].mean()
    for t in ts["impact_t_s"][2:8]:
        k = int(round(t * FS))
        ref = even.physical(0, n)["accel"]
        assert np.abs(acc[k - 40:k + 80]).max() > 0.3 * np.abs(ref - ref.mean()).max()


def test_mount_resonance_raises_the_band_edge():
    a0 = RigSignals(SimConfig(conditions=Conditions(415, 1.0), mount=0)).chain
    a1 = RigSignals(SimConfig(conditions=Conditions(415, 1.0), mount=2500)).chain
    x = np.zeros(3600)
    x[0] = 1.0  # an impulse: the chain's response
    g0, g1 = np.abs(np.fft.rfft(a0(x))), np.abs(np.fft.rfft(a1(x)))
    k = int(round(1000 * 60 / 415))  # harmonic at ~1 kHz
    assert g1[k] / g0[k] == pytest.approx(1 / (1 - (1000 / 2500) ** 2), rel=0.02)


def test_adc_noise_adds_to_every_channel():
    n = 200_000
    a, b = _sig(adc_noise=0.0).counts(0, n).astype(float), _sig(adc_noise=2.0).counts(0, n).astype(float)
    for j in (1, 2, 3):  # the channels whose sensor noise is small in counts
        assert np.std(b[:, j] - a[:, j]) == pytest.approx(2.0, rel=0.1), j


def test_realistic_counts_are_a_pure_function_of_seed_and_index():
    sig = _sig(pulse_faults=0.05, wobble=0.03)
    whole = sig.counts(0, 30_000)
    parts = np.concatenate([sig.counts(0, 7), sig.counts(7, 12_000), sig.counts(12_007, 17_993)])
    np.testing.assert_array_equal(whole, parts)
    np.testing.assert_array_equal(_sig(pulse_faults=0.05, wobble=0.03).counts(20_000, 5000), whole[20_000:25_000])


@pytest.mark.parametrize("query", ["hum=-1", "spread=3", "jitter=nan", "wobble=0.5", "pulse_faults=0.9",
                                   "adc_noise=inf", "mount=-5", "realism=maybe", "model=other", "bandwidth=1"])
def test_bad_realism_options_are_refused(query):
    with pytest.raises(UsageError):
        SimConfig.from_url("sim://rig?" + query)


def test_realism_options_round_trip_through_the_url():
    cfg = SimConfig.from_url("sim://rig?speed=415&hum=0&wobble=0.02&realism=1&model=identified&bandwidth=none")
    assert cfg.hum == 0.0 and cfg.wobble == 0.02 and cfg.model == "identified" and cfg.bandwidth is None
    assert SimConfig.from_url(cfg.to_url()) == cfg
    assert SimConfig.from_url("sim://rig?realism=0").effect("hum") == 0.0
