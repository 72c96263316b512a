"""Sensors: ADC model, calibrations against hand computations, health checks (warn / refuse), identification."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labrig.drivers.sensors import (
    BRIDGE_TYPES,
    DEAD_MIN_SAMPLES,
    G0,
    PULLEY_RATIO,
    SENSOR_CLASSES,
    Accelerometer,
    Adc,
    DigitalChannel,
    HealthWarning,
    MotorCurrentSensor,
    Sensor,
    StrainBridgeAmplifier,
    Tachometer,
    default_sensors,
    sensors_from_identification,
    warn_health,
)
from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.errors import ConfigError, DeviceError
from labrig.rig import Conditions

# datasheet-style numbers of the rig's DAQ: 16 bit, ±10 V
LSB_V = 20.0 / 65536  # 305.17578125 µV per count
ALL_COUNTS = np.arange(65536, dtype=np.uint16)

SENSORS = [
    Accelerometer(),
    Accelerometer(sensitivity_V_per_g=0.1, zero_offset_V=0.12, range_g=50.0),
    Tachometer(),
    Tachometer(volts_per_krpm=2.5, pulley_ratio=2.0),
    MotorCurrentSensor(),
    MotorCurrentSensor(sensitivity_V_per_A=0.04, zero_offset_V=2.47),
    StrainBridgeAmplifier(),
    StrainBridgeAmplifier(adc=Adc(bits=12, range_V=10.0), gain=1000.0),
]
IDS = [f"{type(s).__name__}-{i}" for i, s in enumerate(SENSORS)]


def _rng_counts(level: int, n: int, spread: int = 3, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(level + rng.integers(-spread, spread + 1, n), 0, 65535).astype(np.uint16)


# --- the ADC -----------------------------------------------------------------------------------
def test_adc_offset_binary_by_hand():
    adc = Adc()
    assert adc.volts_per_count == LSB_V and adc.zero_count == 32768 and adc.max_count == 65535
    np.testing.assert_array_equal(adc.counts_to_volts([0, 32768, 65535]), [-10.0, 0.0, 10.0 - LSB_V])
    np.testing.assert_array_equal(adc.volts_to_counts([-10.0, 0.0, 1.0, 10.0 - LSB_V]), [0, 32768, 32768 + 3277, 65535])
    # clipping at the rails, including ±inf
    np.testing.assert_array_equal(adc.volts_to_counts([-25.0, 11.0, -np.inf, np.inf]), [0, 65535, 0, 65535])
    assert adc.volts_to_counts([0.0]).dtype == np.uint16
    with pytest.raises(ValueError, match="NaN"):
        adc.volts_to_counts([0.0, np.nan])


@pytest.mark.parametrize("kwargs, needle", [({"bits": 24}, "bits must be 1..16"), ({"bits": 0}, "bits"),
                                            ({"range_V": 0.0}, "range_V"), ({"range_V": "20"}, "must be a number"),
                                            ({"bits": 16.0}, "whole number")])
def test_adc_rejects_bad_parameters(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        Adc(**kwargs)


# --- conversions -------------------------------------------------------------------------------
@pytest.mark.parametrize("sensor", SENSORS, ids=IDS)
def test_every_count_survives_physical_and_back(sensor):
    counts = ALL_COUNTS[: sensor.adc.max_count + 1]
    np.testing.assert_array_equal(sensor.to_counts(sensor.to_physical(counts)), counts)


@pytest.mark.parametrize("sensor", SENSORS, ids=IDS)
@settings(max_examples=200, deadline=None)
@given(u=st.floats(0.0, 1.0))
def test_to_physical_of_to_counts_is_within_half_a_count(sensor, u):
    lo, hi = sorted(float(v) for v in sensor.to_physical([0, sensor.adc.max_count]))
    x = lo + u * (hi - lo)
    back = float(sensor.to_physical(sensor.to_counts(x)))
    assert abs(back - x) <= 0.5 * abs(sensor.scale) * (1 + 1e-9)


@pytest.mark.parametrize("sensor", SENSORS, ids=IDS)
def test_conversions_are_vectorised_and_scale_offset_is_the_map(sensor):
    counts = np.array([[0, 1000], [32768, 65535]]) % (sensor.adc.max_count + 1)
    phys = sensor.to_physical(counts)
    assert phys.shape == (2, 2) and phys.dtype == np.float64
    np.testing.assert_allclose(phys, sensor.scale * counts + sensor.offset, rtol=0, atol=1e-12 * abs(sensor.offset))
    assert sensor.to_counts(phys).shape == (2, 2)


def test_accelerometer_10mV_per_g_on_the_16_bit_10V_adc_by_hand():
    acc = Accelerometer(sensitivity_V_per_g=0.010)
    # one count = 305.176 µV = 0.0305176 g = 0.299275 m/s²; count 0 = -10 V = -1000 g
    assert acc.scale == pytest.approx(305.17578125e-6 / 0.010 * 9.80665, rel=1e-12)
    assert acc.scale == pytest.approx(0.2992752075, rel=1e-9)
    assert acc.offset == pytest.approx(-1000 * 9.80665, rel=1e-12)
    assert float(acc.to_physical(32768)) == 0.0
    assert int(acc.to_counts(100 * G0)) == 32768 + round(1.0 / LSB_V)  # 100 g = 1 V = 3277 counts
    shifted = Accelerometer(sensitivity_V_per_g=0.010, zero_offset_V=0.05)  # 50 mV bias = 5 g
    assert shifted.offset == pytest.approx(-(10.0 + 0.05) / 0.010 * 9.80665, rel=1e-12)
    assert float(shifted.to_physical(shifted.adc.volts_to_counts(0.05))) == pytest.approx(0.0, abs=shifted.scale / 2)


def test_tachometer_crank_rpm_is_motor_rpm_over_the_pulley_ratio_3():
    tach = Tachometer()
    assert PULLEY_RATIO == 3.0 and tach.pulley_ratio == 3.0
    # 3 V per 1000 motor rpm: 1662 motor rpm (554 crank rpm) gives 4.986 V
    volts = 1662 * 3.0 / 1000
    counts = tach.adc.volts_to_counts(volts)
    assert float(tach.motor_rpm_from_counts(counts)) == pytest.approx(1662, abs=0.5 * LSB_V * 1000 / 3)
    assert float(tach.to_physical(counts)) == pytest.approx(554, abs=0.5 * LSB_V * 1000 / 3 / 3)
    assert tach.scale == pytest.approx(LSB_V * 1000 / 3.0 / 3.0, rel=1e-12)
    assert tach.offset == pytest.approx(-10.0 * 1000 / 3.0 / 3.0, rel=1e-12)
    assert float(tach.volts_to_motor_rpm(volts)) == pytest.approx(1662)
    np.testing.assert_allclose(tach.motor_rpm([277, 415, 554]), [831, 1245, 1662])
    np.testing.assert_allclose(tach.crank_rpm(tach.motor_rpm([277.0, 415.0])), [277.0, 415.0])
    two = Tachometer(pulley_ratio=2.0)
    assert float(two.to_physical(counts)) == pytest.approx(1662 / 2, abs=two.scale)


def test_crank_speed_from_the_index_pulse_agrees_with_the_tacho():
    """Simulated rig: mean speed between index pulses == mean of the tacho channel over those revolutions."""
    sig = RigSignals(SimConfig(conditions=Conditions(speed_rpm=415, clearance_mm=0.5), seed=3, noise=False))
    raw = sig.counts(0, 4 * 4098)
    tach, digital = Tachometer(), DigitalChannel()
    edges = digital.rising_edges(raw[:, 4])
    assert len(edges) >= 10
    from_index = Tachometer.crank_rpm_from_index(edges, 244e-6)
    np.testing.assert_allclose(from_index, 415, rtol=0.01)
    speed = tach.to_physical(raw[:, 1])
    per_rev = np.array([speed[a:b].mean() for a, b in zip(edges[:-1], edges[1:])])
    np.testing.assert_allclose(from_index, per_rev, rtol=4e-3)
    assert tach.index_channel() == DigitalChannel(index_bit=0)


def test_motor_current_by_hand_and_zeroed_takes_the_rest_mean():
    cur = MotorCurrentSensor()  # 100 mV/A, 2.5 V at 0 A
    assert int(cur.to_counts(0.0)) == 32768 + 8192  # 2.5 V = 8192 counts above mid-scale
    assert cur.scale == pytest.approx(LSB_V / 0.1, rel=1e-12) and cur.offset == pytest.approx(-125.0, rel=1e-12)
    rest = _rng_counts(32768 + 7963, 2000, spread=6, seed=5)  # this unit's Hall sensor idles at ~2.43 V
    mean_V = float(np.mean((rest.astype(float) - 32768) * 20 / 65536))
    assert float(np.mean(cur.to_physical(rest))) == pytest.approx((mean_V - 2.5) / 0.1)  # ~ -0.7 A before zeroing
    zeroed = cur.zeroed(rest)
    assert zeroed.zero_offset_V == pytest.approx(mean_V, rel=1e-12)
    assert zeroed.sensitivity_V_per_A == cur.sensitivity_V_per_A
    assert float(np.mean(zeroed.to_physical(rest))) == pytest.approx(0.0, abs=1e-9)
    assert cur.zero_offset_V == 2.5, "zeroed() returns a copy"
    with pytest.raises(DeviceError, match="no samples"):
        cur.zeroed(np.zeros(0, np.uint16))
    with pytest.raises(DeviceError, match="rail"):
        cur.zeroed(np.concatenate([rest, [65535]]).astype(np.uint16))


def test_strain_amplifier_channel_is_volts_and_its_bridge_converts_to_microstrain_by_hand():
    amp = StrainBridgeAmplifier()
    assert amp.scale == LSB_V and amp.offset == -10.0
    from labrig.analysis.signals.strain import BRIDGES, volts_to_microstrain

    assert BRIDGE_TYPES == BRIDGES
    cfg = amp.bridge_config()
    assert (cfg.bridge, cfg.excitation_V, cfg.gain, cfg.gauge_factor, cfg.gauge_resistance_ohm) == \
        ("half-bending", 5.0, 500.0, 2.0, 350.0)
    # half bending: eps = 2 V_r / GF with V_r = V_out / (G V_ex): 0.25 V / 2500 = 1e-4 -> 100 microstrain
    assert float(volts_to_microstrain(0.25, cfg)) == pytest.approx(100.0, rel=1e-12)
    cal = amp.calibration()
    for key in ("excitation_V", "gain", "gauge_factor", "gauge_resistance_ohm", "bridge"):
        assert key in cal


# --- saturation ---------------------------------------------------------------------------------
@pytest.mark.parametrize("sensor", SENSORS, ids=IDS)
def test_clipping_at_the_rails_is_flagged_as_saturation(sensor):
    lo, hi = sorted(float(v) for v in sensor.to_physical([0, sensor.adc.max_count]))
    span = hi - lo
    counts = sensor.to_counts([lo - 10 * span, hi + 10 * span, 0.5 * (lo + hi)])
    assert sorted(counts[:2].tolist()) == [0, sensor.adc.max_count]
    np.testing.assert_array_equal(sensor.saturated(counts), [True, True, False])


def test_accelerometer_beyond_its_own_range_is_saturated_before_the_adc_rail():
    acc = Accelerometer(range_g=500.0)  # the ADC reaches ±1000 g
    counts = acc.to_counts(np.array([0.0, 499.0, 501.0, -501.0, 2000.0]) * G0)
    np.testing.assert_array_equal(acc.saturated(counts), [False, False, True, True, True])


# --- health checks: warn and refuse ----------------------------------------------------------------
def _neutral_count(sensor: Sensor) -> int:
    """A count that reads a healthy value (1.5 A for the motor current, zero otherwise)."""
    return int(sensor.to_counts(1.5 if isinstance(sensor, MotorCurrentSensor) else 0.0))


def _with_fraction_at_rail(sensor: Sensor, fraction: float, n: int = 2000) -> np.ndarray:
    counts = _rng_counts(_neutral_count(sensor), n, spread=200, seed=1)
    counts[: int(round(fraction * n))] = 65535
    return counts


@pytest.mark.parametrize("sensor", SENSORS, ids=IDS)
def test_healthy_data_gives_no_warning(sensor):
    assert sensor.health_check(_rng_counts(_neutral_count(sensor), 1024)) == []


@pytest.mark.parametrize("cls", list(SENSOR_CLASSES.values()))
def test_some_saturation_warns_with_a_one_line_message(cls):
    sensor = cls()
    problems = sensor.health_check(_with_fraction_at_rail(sensor, 0.03))
    assert len(problems) == 1 and "\n" not in problems[0]
    assert problems[0].startswith(f"{sensor.channel}: 3.0 % of samples") and "saturating" in problems[0]
    assert sensor.health_check(_with_fraction_at_rail(sensor, 0.005)) == []  # below the 1 % threshold
    with pytest.warns(HealthWarning, match="saturating"):
        warn_health(problems)


@pytest.mark.parametrize("cls", list(SENSOR_CLASSES.values()))
def test_saturating_on_most_samples_is_refused(cls):
    sensor = cls()
    assert sensor.health_check(_with_fraction_at_rail(sensor, 0.45))  # warns, but goes on
    with pytest.raises(DeviceError, match=rf"^{sensor.channel}: 60.0 % of samples .*refusing") as info:
        sensor.health_check(_with_fraction_at_rail(sensor, 0.60))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("cls", list(SENSOR_CLASSES.values()))
def test_a_dead_constant_channel_is_refused(cls):
    sensor = cls()
    with pytest.raises(DeviceError, match=rf"^accel2: channel reads a constant 33000 counts .*dead or disconnected; "
                                          rf"check the {cls.__name__}"):
        sensor.health_check(np.full(1024, 33000, np.uint16), name="accel2")
    with pytest.raises(DeviceError, match="negative ADC rail"):
        sensor.health_check(np.zeros(1024, np.uint16))
    # one count of change is a live (quiet) input; too few samples cannot tell
    live = np.full(1024, 33000, np.uint16)
    live[500] += 1
    assert not any("dead" in p for p in sensor.health_check(live))
    assert not any("dead" in p for p in sensor.health_check(np.full(DEAD_MIN_SAMPLES - 1, 33000, np.uint16)))


def test_accelerometer_saturation_message_names_its_range():
    acc = Accelerometer()
    counts = _rng_counts(int(acc.to_counts(0.0)), 1000, spread=5)
    counts[:50] = acc.to_counts(700 * G0)  # beyond ±500 g but inside the ADC
    counts[50:100] = acc.to_counts(-700 * G0)
    (msg,) = acc.health_check(counts)
    assert "10.0 % of samples at the ADC rail or beyond the accelerometer's ±500 g range" in msg


def test_strain_bridge_far_out_of_balance_warns():
    amp = StrainBridgeAmplifier()
    (msg,) = amp.health_check(_rng_counts(int(amp.to_counts(3.1)), 1024))
    assert msg.startswith("strain_bridge: amplifier output sits at +3.10 V") and "out of balance" in msg
    assert amp.health_check(_rng_counts(int(amp.to_counts(-1.5)), 1024)) == []
    tight = amp.with_calibration(max_imbalance_V=1.0)
    (msg,) = tight.health_check(_rng_counts(int(amp.to_counts(-1.5)), 1024))
    assert "-1.50 V" in msg and "±1 V" in msg


def test_sensor_specific_warnings():
    tach = Tachometer()
    (msg,) = tach.health_check(_rng_counts(int(tach.to_counts(-277.0)), 1024))
    assert "polarity is reversed" in msg
    cur = MotorCurrentSensor()
    (msg,) = cur.health_check(_rng_counts(int(cur.to_counts(-2.0)), 1024))
    assert msg.startswith("current: mean motor current reads -2.00 A")
    acc = Accelerometer()
    (msg,) = acc.health_check(_rng_counts(int(acc.to_counts(80 * G0)), 1024))
    assert "zero is off" in msg


def test_the_simulated_rig_is_healthy_at_all_speeds():
    for speed in (277, 415, 554):
        sig = RigSignals(SimConfig(conditions=Conditions(speed_rpm=speed, clearance_mm=1.0), seed=1))
        raw = sig.counts(0, 1024)
        sensors = sensors_from_identification(sig.identification()["channels"])
        for col, (name, sensor) in enumerate(sensors.items()):
            assert sensor.health_check(raw[:, col], name=name) == [], (speed, name)


def test_acquisition_refuses_a_dead_accelerometer(tmp_path):
    """End to end: the simulated DAQ with its accelerometer unplugged; the session is closed as failed."""
    from conftest import dead_accelerometer_device

    from labrig.acquisition import Acquisition
    from labrig.session import open_session

    device = dead_accelerometer_device("sim://rig?seed=1&rate=max")
    out = tmp_path / "dead.h5"
    try:
        with pytest.raises(DeviceError, match="accel: channel reads a constant 32768 counts"):
            Acquisition(device, out, n_samples=8192, handle_signals=False).run()
    finally:
        device.close()
    with open_session(out) as s:
        assert s.status == "failed" and "accel: channel reads a constant" in s.status_reason
        assert s.n_samples < 8192


# --- calibration dicts ----------------------------------------------------------------------------
@pytest.mark.parametrize("sensor", SENSORS, ids=IDS)
def test_from_calibration_round_trips_calibration(sensor):
    cal = sensor.calibration()
    again = type(sensor).from_calibration(cal)
    assert again == sensor and again.calibration() == cal
    assert again.scale == sensor.scale and again.offset == sensor.offset
    # the same through JSON (how sessions store it)
    import json

    assert type(sensor).from_calibration(json.loads(json.dumps(cal))) == sensor


def test_toml_style_ints_become_floats():
    acc = Accelerometer.from_calibration({"sensitivity_V_per_g": 1, "range_g": 50})
    assert acc.sensitivity_V_per_g == 1.0 and isinstance(acc.sensitivity_V_per_g, float)
    assert acc.calibration() == Accelerometer(sensitivity_V_per_g=1.0, range_g=50.0).calibration()


@pytest.mark.parametrize("cls, cal, needle", [
    (Accelerometer, {"sensitivity_V_per_gee": 0.01}, r"unknown calibration parameter\(s\) \['sensitivity_V_per_gee'\]"),
    (Accelerometer, {"sensitivity_V_per_g": "0.01"}, "sensitivity_V_per_g must be a number"),
    (Accelerometer, {"sensitivity_V_per_g": True}, "sensitivity_V_per_g must be a number"),
    (Accelerometer, {"sensitivity_V_per_g": [0.01]}, "must be a number"),
    (Accelerometer, {"sensitivity_V_per_g": float("nan")}, "must be finite"),
    (Accelerometer, {"sensitivity_V_per_g": 0.0}, "must not be zero"),
    (Accelerometer, {"range_g": -5.0}, "range_g must be positive"),
    (Tachometer, {"pulley_ratio": 0.0}, "pulley_ratio must be positive"),
    (Tachometer, {"index_bit": 1.5}, "whole number"),
    (Tachometer, {"index_bit": 16}, "0..15"),
    (MotorCurrentSensor, {"zero_offset_V": "2.5"}, "zero_offset_V must be a number"),
    (StrainBridgeAmplifier, {"bridge": "half"}, "unknown bridge 'half'"),
    (StrainBridgeAmplifier, {"bridge": 2}, "bridge must be text"),
    (StrainBridgeAmplifier, {"gain": -500.0}, "gain must be positive"),
    (StrainBridgeAmplifier, {"lead_resistance_ohm": -0.1}, "lead_resistance_ohm must be zero or positive"),
    (StrainBridgeAmplifier, {"adc": {"bits": 16, "range": 20}}, r"Adc: unknown parameter\(s\) \['range'\]"),
    (StrainBridgeAmplifier, {"adc": 16}, "adc must be a table"),
    (Accelerometer, {"sensitivity_V_per_g": 0.02, "scale_per_count": Accelerometer().scale}, "disagrees"),
    (Accelerometer, {"offset": "x"}, "disagrees"),
])
def test_from_calibration_rejects_bad_parameters(cls, cal, needle):
    with pytest.raises(ConfigError, match=needle) as info:
        cls.from_calibration(cal)
    assert "\n" not in str(info.value) and cls.__name__ in str(info.value)


def test_from_calibration_rejects_a_non_table():
    with pytest.raises(ConfigError, match="must be a table"):
        Accelerometer.from_calibration([("sensitivity_V_per_g", 0.01)])


def test_with_calibration_changes_one_parameter_and_keeps_the_rest():
    acc = Accelerometer(zero_offset_V=0.01).with_calibration(sensitivity_V_per_g=0.02)
    assert (acc.sensitivity_V_per_g, acc.zero_offset_V) == (0.02, 0.01)
    amp = StrainBridgeAmplifier(adc=Adc(bits=12)).with_calibration(adc={"range_V": 10.0})
    assert amp.adc == Adc(bits=12, range_V=10.0)


# --- identification ---------------------------------------------------------------------------------
def _sim_channels():
    return RigSignals(SimConfig(seed=1)).identification()["channels"]


def test_sensors_from_identification_rebuilds_the_simulator_sensors():
    sensors = sensors_from_identification(_sim_channels())
    assert list(sensors) == ["accel", "tach", "current", "strain_bridge"]
    assert sensors["strain_bridge"] == StrainBridgeAmplifier(zero_offset_V=0.021)
    assert sensors["accel"] == default_sensors()["accel"]


def test_sensors_from_identification_applies_overrides():
    sensors = sensors_from_identification(_sim_channels(), {
        "accel": {"sensitivity_V_per_g": 0.0102},
        "strain_bridge": {"gain": 1000, "adc": {"range_V": 10.0}},
    })
    assert sensors["accel"].sensitivity_V_per_g == 0.0102
    assert sensors["accel"].scale == pytest.approx(LSB_V / 0.0102 * G0, rel=1e-12)
    amp = sensors["strain_bridge"]
    assert (amp.gain, amp.zero_offset_V, amp.adc) == (1000.0, 0.021, Adc(bits=16, range_V=10.0))
    assert sensors["tach"] == Tachometer()


@pytest.mark.parametrize("overrides, needle", [
    ({"accel": {"sensitivity": 0.01}}, r"rig config \[calibration.accel\]: Accelerometer: unknown calibration"),
    ({"accel": {"sensitivity_V_per_g": "ten mV"}}, r"\[calibration.accel\]: .*must be a number"),
    ({"accel": 0.01}, r"\[calibration.accel\] must be a table"),
    ({"accel9": {"range_g": 50.0}}, r"channel\(s\) \['accel9'\] that the device does not have"),
    ({"digital": {"index_bit": 2}}, "digital channel"),
])
def test_sensors_from_identification_rejects_bad_overrides(overrides, needle):
    with pytest.raises(ConfigError, match=needle):
        sensors_from_identification(_sim_channels(), overrides)


def test_overrides_for_another_stream_can_be_left_to_the_caller():
    sensors = sensors_from_identification(_sim_channels(), {"accel9": {"range_g": 50.0}}, check_unknown_overrides=False)
    assert "accel9" not in sensors


def test_sensors_from_identification_rejects_unknown_or_inconsistent_channels():
    channels = _sim_channels()
    with pytest.raises(DeviceError, match=r"channel 'vib' with unknown sensor 'Piezo'; labrig knows \['Accelerometer'"):
        sensors_from_identification(channels + [{"name": "vib", "sensor": "Piezo", "calibration": {}}])
    with pytest.raises(DeviceError, match="twice"):
        sensors_from_identification(channels + [channels[0]])
    with pytest.raises(DeviceError, match="without a name"):
        sensors_from_identification([{"sensor": "Accelerometer"}])
    wrong_units = [dict(channels[0], units="g")]
    with pytest.raises(DeviceError, match=r"'accel' \(Accelerometer\) in 'g'"):
        sensors_from_identification(wrong_units)
    bad_cal = [dict(channels[0], calibration={"sensitivity_V_per_g": 0.0})]
    with pytest.raises(DeviceError, match="device channel 'accel': Accelerometer: sensitivity_V_per_g must not be zero"):
        sensors_from_identification(bad_cal)
    stale = [dict(channels[0], calibration={**channels[0]["calibration"], "sensitivity_V_per_g": 0.02})]
    with pytest.raises(DeviceError, match="scale_per_count .* disagrees"):
        sensors_from_identification(stale)


# --- the digital channel -------------------------------------------------------------------------------
def test_rising_edges_by_hand():
    words = np.array([0, 1, 1, 0, 1, 0, 0, 1], np.uint16)
    np.testing.assert_array_equal(DigitalChannel().rising_edges(words), [1, 4, 7])
    np.testing.assert_array_equal(DigitalChannel().rising_edges(words[1:], previous_word=0), [0, 3, 6])
    np.testing.assert_array_equal(DigitalChannel().rising_edges(words[1:], previous_word=1), [3, 6])
    other_bits = np.array([0b1000, 0b1110, 0b0110, 0b1111, 0b0001], np.uint16)  # index on bit 3
    np.testing.assert_array_equal(DigitalChannel(index_bit=3).rising_edges(other_bits), [0, 3])
    np.testing.assert_array_equal(DigitalChannel(index_bit=3).rising_edges(other_bits, previous_word=0b1000), [3])
    assert DigitalChannel().rising_edges(np.zeros(0, np.uint16), previous_word=1).size == 0
    with pytest.raises(ConfigError, match="0..15"):
        DigitalChannel(index_bit=16)


@settings(max_examples=100, deadline=None)
@given(bits=st.lists(st.booleans(), min_size=1, max_size=300), cuts=st.lists(st.integers(0, 300), max_size=6),
       index_bit=st.integers(0, 15), noise=st.integers(0, 65535))
def test_rising_edges_carry_over_across_blocks(bits, cuts, index_bit, noise):
    """Edges found block by block (previous_word = last word of the block before) == edges of the whole."""
    mask = np.uint16(0xFFFF ^ (1 << index_bit))
    words = (np.array(bits, np.uint16) << index_bit) | (np.uint16(noise) & mask)
    ch = DigitalChannel(index_bit=index_bit)
    whole = ch.rising_edges(words)
    expected = [i for i in range(len(bits)) if bits[i] and (i == 0 or not bits[i - 1])]
    np.testing.assert_array_equal(whole, expected)
    bounds = sorted({0, len(words), *(c for c in cuts if c < len(words))})
    found, previous = [], 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        found.extend((a + ch.rising_edges(words[a:b], previous_word=previous)).tolist())
        previous = int(words[b - 1])
    assert found == expected


def test_sensor_classes_and_defaults_are_consistent():
    assert set(SENSOR_CLASSES) == {"Accelerometer", "Tachometer", "MotorCurrentSensor", "StrainBridgeAmplifier"}
    for name, sensor in default_sensors().items():
        assert isinstance(sensor, Sensor) and sensor.channel == name
        assert sensor.describe()["sensor"] in SENSOR_CLASSES
        for key in sensor.calibration():
            if key not in ("adc", "scale_per_count", "offset"):
                assert key in type(sensor).parameter_units, key
    assert not math.isnan(sum(s.scale for s in default_sensors().values()))


def test_health_warning_is_a_user_warning():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warn_health(["a: one", "b: two"])
    assert [str(w.message) for w in caught] == ["a: one", "b: two"]
    assert all(issubclass(w.category, HealthWarning) and issubclass(w.category, UserWarning) for w in caught)
