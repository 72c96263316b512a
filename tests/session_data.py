"""Session test data shared by tests/test_session.py and the writer subprocesses it starts (which import
only this light module, not the test module with its test-only dependencies)."""
from __future__ import annotations

import numpy as np

from labrig.session import ChannelSpec


def rig_channels() -> list[ChannelSpec]:
    return [
        ChannelSpec("accel", "accel_m_s2", "m/s^2", 0.01, -327.68, sensor="ADXL1002",
                    calibration={"sensitivity_mV_per_g": 40.0, "offset_counts": 32768}),
        ChannelSpec("tach", "crank_speed_rpm", "rpm", 0.05, 0.0, sensor="encoder"),
        ChannelSpec("current", "current_A", "A", 0.001, -32.768, sensor="ACS712"),
        ChannelSpec("strain_bridge", "strain_bridge_V", "V", 5.0 / 65535, -2.5, sensor="HX711"),
        ChannelSpec("digital", "digital", "bits", 1.0, 0.0),
    ]


def expected_raw(first: int, n: int, n_channels: int = 5) -> np.ndarray:
    """Deterministic raw counts: sample index and channel encoded so any misplacement shows."""
    idx = np.arange(first, first + n, dtype=np.int64)[:, None]
    ch = np.arange(n_channels, dtype=np.int64)[None, :]
    return ((idx * 7 + ch * 1000 + (idx // 65536) * 13) % 65536).astype(np.uint16)
