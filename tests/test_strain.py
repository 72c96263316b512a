"""Bridge equations against an independent resistor model of the Wheatstone bridge, tare, shunt calibration."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labrig.analysis.signals.cycles import FS, crank_angle
from labrig.analysis.signals.strain import (
    BRIDGES,
    BridgeConfig,
    dominant_frequency,
    measure_step,
    microstrain_to_volts,
    shunt_calibration_factor,
    strain_per_revolution,
    tare,
    volts_to_microstrain,
)
from labrig.errors import AnalysisError, UsageError


def bridge_ratio_from_resistors(eps, cfg: BridgeConfig, shunt_ohm=None):
    """Independent model: arm resistances -> thesis eq. (19) V_O/V_EX = R3/(R3+R4) - R2/(R1+R2).

    Arms: R3 = active tension gauge (+ lead), R4 = its neighbour on the same side (+ lead), R1/R2 the other side.
    Tension-positive: a larger R3 raises the output.
    """
    rg, rl, gf, nu = cfg.gauge_resistance_ohm, cfg.lead_resistance_ohm, cfg.gauge_factor, cfg.poisson_ratio
    x = gf * np.asarray(eps, dtype=float)
    gauge_t = rg * (1 + x)
    if shunt_ohm is not None:
        gauge_t = gauge_t * shunt_ohm / (gauge_t + shunt_ohm)
    if cfg.bridge == "quarter":  # 3-wire: one lead in the gauge arm, one in the adjacent completion arm
        r3, r4, r1, r2 = gauge_t + rl, rg + rl, rg, rg
    elif cfg.bridge == "half-axial":  # active gauge + transverse (Poisson) gauge in adjacent arms
        r3, r4, r1, r2 = gauge_t + rl, rg * (1 - nu * x) + rl, rg, rg
    elif cfg.bridge == "half-bending":  # tension gauge + compression gauge in adjacent arms
        r3, r4, r1, r2 = gauge_t + rl, rg * (1 - x) + rl, rg, rg
    else:  # full-bending: opposite arms equal; remote-sensed excitation (no lead effect)
        r3, r4, r1, r2 = gauge_t, rg * (1 - x), rg * (1 + x), rg * (1 - x)
    return r3 / (r3 + r4) - r2 / (r1 + r2)


CONFIGS = [
    BridgeConfig(bridge=b, excitation_V=ex, gain=g, gauge_factor=gf, lead_resistance_ohm=rl, gauge_resistance_ohm=rg)
    for b in BRIDGES
    for ex, g, gf, rl, rg in ((5.0, 1000.0, 2.0, 0.0, 350.0), (2.5, 500.0, 2.1, 1.7, 120.0))
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: f"{c.bridge}-RL{c.lead_resistance_ohm}")
def test_exact_formulas_match_resistor_model(cfg):
    eps = np.linspace(-5000e-6, 5000e-6, 101)  # up to 5000 microstrain, where nonlinearity matters
    v = bridge_ratio_from_resistors(eps, cfg) * cfg.gain * cfg.excitation_V
    np.testing.assert_allclose(microstrain_to_volts(eps * 1e6, cfg), v, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(volts_to_microstrain(v, cfg), eps * 1e6, rtol=1e-10, atol=1e-9)
    # zero offset handling
    np.testing.assert_allclose(volts_to_microstrain(v + 0.3, cfg, zero_V=0.3), eps * 1e6, rtol=1e-9, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(eps=st.floats(-20000, 20000), bridge=st.sampled_from(BRIDGES), rl=st.floats(0, 10), linear=st.booleans())
def test_inverse_roundtrip(eps, bridge, rl, linear):
    cfg = BridgeConfig(bridge=bridge, lead_resistance_ohm=rl)
    v = microstrain_to_volts(np.array([eps]), cfg, linear=linear)
    assert volts_to_microstrain(v, cfg, linear=linear)[0] == pytest.approx(eps, rel=1e-9, abs=1e-7)


def test_hand_computed_examples():
    # quarter, 5 V, G 1000, GF 2, 1000 ue: x = 0.002, V_r = 0.002 / (4 + 0.004) -> 2.4975025 V (linear 2.5 V)
    q = BridgeConfig(bridge="quarter")
    assert microstrain_to_volts(1000.0, q) == pytest.approx(2.4975024975, rel=1e-9)
    assert microstrain_to_volts(1000.0, q, linear=True) == pytest.approx(2.5, rel=1e-12)
    assert volts_to_microstrain(2.5, q) == pytest.approx(1000.0 * 4 / (4 - 2 * 2 * 0.0005 * 2), rel=1e-9)
    # half-bending (the rig): 500 ue -> V_r = 2 * 500e-6 / 2 = 5e-4 -> 2.5 V; with R_L = 3.5 ohm (r = 0.01) 2.4752475 V
    h = BridgeConfig()
    assert microstrain_to_volts(500.0, h) == pytest.approx(2.5, rel=1e-12)
    assert microstrain_to_volts(500.0, BridgeConfig(lead_resistance_ohm=3.5)) == pytest.approx(2.4752475248, rel=1e-9)
    assert volts_to_microstrain(2.5, h, linear=True) == pytest.approx(500.0)
    # full-bending: 250 ue -> V_r = 2 * 250e-6 = 5e-4 -> 2.5 V
    assert microstrain_to_volts(250.0, BridgeConfig(bridge="full-bending")) == pytest.approx(2.5, rel=1e-12)
    # half-axial, nu 0.3: V_r = 0.002 * 1.3 / (4 + 2 * 0.002 * 0.7) = 6.4954532e-4 -> 3.2477266 V
    a = BridgeConfig(bridge="half-axial")
    assert microstrain_to_volts(1000.0, a) == pytest.approx(3.2477265914, rel=1e-9)


def test_linearisation_error_is_the_known_nonlinearity():
    """Quarter bridge: linear reading overestimates tension by ~GF*eps/2 (TN-507): 0.1 % at 1000 ue, GF 2."""
    q = BridgeConfig(bridge="quarter")
    v = microstrain_to_volts(1000.0, q)
    lin = volts_to_microstrain(v, q, linear=True)
    assert (1000.0 - lin) / 1000.0 == pytest.approx(2.0 * 1000e-6 / 2, rel=0.01)


def test_bad_config_rejected():
    with pytest.raises(UsageError):
        BridgeConfig(bridge="diagonal")
    with pytest.raises(UsageError):
        BridgeConfig(gain=0)


def test_tare_window_and_first_revolution():
    rng = np.random.default_rng(0)
    n = 20_000
    pulses = np.arange(500, n, 900)
    ca = crank_angle(n, pulses)
    zero = 0.137
    v = zero + 0.5 * np.sin(ca.angle_rad) + rng.normal(0, 0.002, n)  # zero-mean bending over a revolution
    v[:400] = zero + rng.normal(0, 0.002, 400)  # at rest before the start
    assert tare(v, window=(0, 400)) == pytest.approx(zero, abs=5e-4)
    assert tare(v, crank=ca) == pytest.approx(zero, abs=5e-4)
    assert tare(v[1000:], crank=ca, sample_offset=1000) == pytest.approx(zero, abs=5e-4)
    with pytest.raises(AnalysisError):
        tare(v, window=(0, n + 1))


def test_shunt_calibration_recovers_gain_and_lead_error():
    """Synthetic rig with an actual gain of 955 and 2 ohm leads (nominal says 1000 and 0): the shunt step fixes it."""
    nominal = BridgeConfig()  # half-bending, G 1000, R_L 0
    actual = BridgeConfig(gain=955.0, lead_resistance_ohm=2.0)
    rs = 100_000.0
    rng = np.random.default_rng(3)
    n = 8_000
    step_true = bridge_ratio_from_resistors(0.0, actual, shunt_ohm=rs) * actual.gain * actual.excitation_V
    v = 0.05 + rng.normal(0, 0.003, n)
    v[4000:] += step_true
    measured = measure_step(v, before=(500, 3900), after=(4100, 7900))
    cal = shunt_calibration_factor(nominal, rs, measured)
    assert measured == pytest.approx(step_true, rel=2e-3)
    # expected factor: (1000 / 955) * lead desensitisation; compare with the resistor model directly
    expected_factor = (bridge_ratio_from_resistors(0.0, nominal, shunt_ohm=rs) * 1000.0) / (
        bridge_ratio_from_resistors(0.0, actual, shunt_ohm=rs) * 955.0)
    assert cal.factor == pytest.approx(expected_factor, rel=3e-3)
    assert cal.factor == pytest.approx(1000.0 / 955.0 * (1 + 2.0 / 350.0), rel=3e-3)
    # shunting one half-bridge arm reads about half the quarter-bridge simulated strain -R_G / (GF (R_G + R_S))
    assert cal.simulated_microstrain == pytest.approx(-0.5e6 * 350.0 / (2.0 * (350.0 + rs)), rel=2e-3)
    # corrected strains are right: strain generated by the actual rig, converted with the nominal config
    eps_true = 800.0 * np.sin(np.linspace(0, 20, 5000))
    v_sig = microstrain_to_volts(eps_true, actual)
    eps_nominal = volts_to_microstrain(v_sig, nominal)
    assert np.abs(eps_nominal - eps_true).max() > 30.0  # uncorrected: ~5 % off
    np.testing.assert_allclose(cal.factor * eps_nominal, eps_true, rtol=0, atol=800 * 3e-3)
    with pytest.raises(AnalysisError):
        shunt_calibration_factor(nominal, rs, -measured)


def test_strain_per_revolution_peaks_and_coupler_mode():
    fs = FS
    speed = 415.0
    n = int(6 * fs)
    t = np.arange(n) / fs
    theta = 2 * np.pi * speed / 60 * t + 0.4
    pulses = np.flatnonzero(np.diff(np.floor(theta / (2 * np.pi))) > 0) + 1
    ca = crank_angle(n, pulses, index_angle_rad=0.0)
    mode_hz = 87.0
    strain = 120 * np.sin(theta) - 60 * np.cos(2 * theta) + 25 * np.sin(2 * np.pi * mode_hz * t)
    df = strain_per_revolution(strain, ca)
    assert len(df) == pulses.size - 1
    for r, row in df.iterrows():  # reference per revolution (test only)
        seg = strain[pulses[r]:pulses[r + 1]]
        assert row.peak_tension_microstrain == seg.max() and row.peak_compression_microstrain == seg.min()
    np.testing.assert_allclose(df.speed_rpm, speed, rtol=0.01)
    np.testing.assert_allclose(df.dominant_frequency_Hz, mode_hz, atol=3.0)
    # the kinematic harmonics are removed: what is left is the 25 ue mode (RMS 25/sqrt 2, slightly absorbed)
    np.testing.assert_allclose(df.vibration_rms_microstrain, 25 / np.sqrt(2), rtol=0.05)
    df0 = strain_per_revolution(120 * np.sin(theta) - 60 * np.cos(2 * theta), ca)
    assert df0.vibration_rms_microstrain.max() < 0.5  # no mode: nothing left but interpolation of the angle
    quick = strain_per_revolution(strain, ca, vibration=False)
    np.testing.assert_array_equal(quick.peak_tension_microstrain, df.peak_tension_microstrain)
    assert quick.dominant_frequency_Hz.isna().all()
    assert dominant_frequency(strain, fs, fmin_hz=20.0) == pytest.approx(mode_hz, abs=1.5)


def test_strain_plot(tmp_path):
    from labrig.analysis.plots import plot_strain_per_revolution

    n = int(3 * FS)
    theta = 2 * np.pi * 277 / 60 * np.arange(n) / FS
    pulses = np.flatnonzero(np.diff(np.floor(theta / (2 * np.pi))) > 0) + 1
    ca = crank_angle(n, pulses)
    df = strain_per_revolution(100 * np.sin(theta), ca)
    path = tmp_path / "strain.svg"
    fig = plot_strain_per_revolution(df, path=path)
    assert path.stat().st_size > 2_000 and "µε" in fig.axes[0].get_ylabel()
    assert fig.axes[-1].get_xlabel() == "revolution"
    with pytest.raises(UsageError):
        plot_strain_per_revolution(df, path=tmp_path / "strain.bmp")
