"""The shipped sample data opens, analyses and configures as documented."""
from __future__ import annotations

from pathlib import Path

import pytest

from labrig.analysis.pipeline import analyse_session
from labrig.config import load_config
from labrig.session import open_session

SAMPLES = Path(__file__).resolve().parents[1] / "sample_data"


@pytest.mark.parametrize("name", ["sim_277rpm_1mm_steel-5mm.h5", "sim_554rpm_0.5mm_aluminium-3mm.h5",
                                  "model_554rpm_1mm_steel-5mm.h5"])
def test_sample_sessions_open_and_analyse(name):
    path = SAMPLES / name
    with open_session(path) as s:
        assert s.status == "complete" and s.n_samples > 2000 and s.truth is not None
    a = analyse_session(path).as_dict()
    assert a["impacts_per_revolution"] is not None


def test_sample_rig_config_loads():
    cfg = load_config(SAMPLES / "rig.toml")
    assert cfg.speed_rpm == 415 and cfg.coupler == "aluminium-4mm" and cfg.calibration["accel"]["sensitivity_V_per_g"] == 0.0102
