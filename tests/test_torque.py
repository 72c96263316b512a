"""Crank torque from motor current; crank speed and fluctuation."""
from __future__ import annotations

import numpy as np
import pytest

from labrig.analysis.signals.cycles import FS, crank_angle
from labrig.analysis.signals.impact_clusters import synthetic_acceleration
from labrig.analysis.signals.torque import (
    crank_torque_from_current,
    speed_fluctuation_from_index,
    speed_fluctuation_per_revolution,
    speed_from_index,
    torque_per_revolution,
)
from labrig.errors import UsageError


def test_torque_hand_example():
    # 3 * 0.05 N·m/A * (4.2 A - 1.2 A) = 0.45 N·m
    assert crank_torque_from_current(4.2, kt_Nm_per_A=0.05, noload_current_A=1.2) == pytest.approx(0.45)
    assert crank_torque_from_current(1.2, kt_Nm_per_A=0.05, noload_current_A=1.2) == 0.0
    assert crank_torque_from_current(4.2, kt_Nm_per_A=0.05, noload_current_A=1.2, efficiency=0.9) == pytest.approx(0.405)
    with pytest.raises(UsageError):
        crank_torque_from_current(1.0, kt_Nm_per_A=0.0)


def test_torque_per_revolution_energy_balance():
    """Work per revolution = mean torque * 2 pi = mean power * revolution period (independent route)."""
    sig = synthetic_acceleration(6.0, 415.0, clearance=False, speed_fluctuation=0.03, seed=0)
    ca = crank_angle(sig.accel_m_s2.size, sig.index_samples, speed_rpm=sig.speed_rpm)
    kt, i0 = 0.06, 0.8
    true_torque = 0.9 + 0.6 * np.sin(sig.angle_rad) + 0.2 * np.cos(2 * sig.angle_rad)  # N·m at the crank
    current = true_torque / (3 * kt) + i0
    torque = crank_torque_from_current(current, kt_Nm_per_A=kt, noload_current_A=i0)
    np.testing.assert_allclose(torque, true_torque, rtol=1e-12)
    df = torque_per_revolution(torque, ca, speed_rpm=sig.speed_rpm)
    assert len(df) == ca.index_samples.size - 1
    # work from the power integral over a revolution vs  integral T dtheta computed directly
    for r, row in df.iterrows():  # reference per revolution (test only)
        a, b = ca.index_samples[r], ca.index_samples[r + 1]
        work_dtheta = np.trapezoid(torque[a:b + 1], sig.angle_rad[a:b + 1])
        period = (b - a) / FS
        assert row.mean_power_W * period == pytest.approx(work_dtheta, rel=5e-3)
    assert df.mean_Nm.mean() == pytest.approx(0.9, rel=0.03)
    assert df.max_Nm.max() <= 0.9 + 0.8 + 1e-9


def test_speed_from_index_and_fluctuation_from_intervals():
    periods = np.tile([800, 820], 10)  # alternating revolutions
    pulses = np.concatenate(([100], 100 + np.cumsum(periods)))
    df = speed_from_index(pulses)
    np.testing.assert_allclose(df.speed_rpm, 60 * FS / periods)
    np.testing.assert_allclose(df.t_mid_s.iloc[0], (100 + 400) / FS)
    fl = speed_fluctuation_from_index(pulses, window_rev=4)
    expected = (60 * FS / 800 - 60 * FS / 820) / np.mean(60 * FS / periods)
    assert fl["fluctuation"] == pytest.approx(expected, rel=1e-12)
    assert len(fl["per_block"]) == 5
    np.testing.assert_allclose(fl["per_block"].fluctuation, expected, rtol=1e-9)


def test_speed_fluctuation_per_revolution_from_speed_signal():
    sig = synthetic_acceleration(5.0, 554.0, clearance=False, speed_fluctuation=0.02, seed=1)
    ca = crank_angle(sig.accel_m_s2.size, sig.index_samples)
    df = speed_fluctuation_per_revolution(sig.speed_rpm, ca)
    # speed = w0 (1 + 0.02 sin(w0 t)): (max - min) / mean = 0.04 (sampled: a hair less)
    np.testing.assert_allclose(df.fluctuation, 0.04, rtol=0.01)
    np.testing.assert_allclose(df.mean_rpm, 554.0, rtol=0.002)
    # the index-interval route cannot see this within-revolution fluctuation
    assert speed_fluctuation_from_index(sig.index_samples)["fluctuation"] < 0.01
