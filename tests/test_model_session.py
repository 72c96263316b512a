"""`labrig model simulate`: model runs written in the session format, readable like recordings."""
from __future__ import annotations

import json
import math

import numpy as np
from typer.testing import CliRunner

from labrig.analysis.model.kinematics import follower_point, kinematics
from labrig.analysis.model.mechanism import default_mechanism
from labrig.cli import app
from labrig.model_session import simulate_model_session
from labrig.rig import Conditions
from labrig.session import open_session

runner = CliRunner()


def test_ideal_joint_model_session_matches_the_kinematics(tmp_path):
    out = tmp_path / "ideal.h5"
    simulate_model_session(out, Conditions(415, 0.0, "steel-5mm"), duration_s=0.5)
    mech = default_mechanism("steel-5mm")
    with open_session(out) as s:
        assert s.status == "complete" and s.sample_period_ns == 244_000
        assert s.channels["accel"].units == "m/s^2" and s.channels["input_torque"].units == "N*m"
        n = s.n_samples
        t = np.arange(n) * s.sample_period_s
        w2 = 415 * 2 * math.pi / 60
        kin = kinematics(mech, w2 * t, w2)
        _, _, acc = follower_point(mech, kin, 0.020)
        n4 = np.stack((-np.sin(kin.theta4), np.cos(kin.theta4)), axis=1)
        expected = np.sum(acc * n4, axis=1)  # the sensor axis, from point kinematics (independent path)
        got = s.read(["accel"])["accel"]
        np.testing.assert_allclose(got, expected, atol=1e-3)  # storage resolution 1e-3 m/s^2
        revolutions = w2 * t[-1] / (2 * math.pi)
        assert len(s.events("crank_index")) == int(revolutions)
        assert np.allclose(s.read(["tach"])["tach"], 415.0)


def test_clearance_model_session_has_contact_and_impacts(tmp_path):
    out = tmp_path / "clear.h5"
    summary = simulate_model_session(out, Conditions(554, 1.0, "steel-5mm"), duration_s=0.5)
    with open_session(out) as s:
        force = np.hypot(*[s.read([c])[c] for c in ("contact_force_x", "contact_force_y")])
        journal = np.hypot(*[s.read([c])[c] for c in ("journal_x", "journal_y")])
        assert force.max() > 50 and summary["impacts"] > 0
        assert journal.max() <= 0.5e-3 + 1e-4  # the journal stays in its sleeve (radial clearance + penetration)
        assert s.truth["impact_t_s"].size == summary["impacts"]
        phase = s.read(["phase"], raw=True)["phase"]
        assert set(np.unique(phase)) <= {0, 1, 2} and (phase == 0).any()


def test_model_simulate_cli(tmp_path):
    out = tmp_path / "cli.h5"
    r = runner.invoke(app, ["model", "simulate", "--speed", "277", "--clearance", "0.5", "--duration", "0.3",
                            "--output", str(out), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["n_samples"] == round(0.3 / 0.000244) and data["peak_accel_m_s2"] > 0
    assert 0 <= data["energy_residual_fraction"] <= 1e-3
    again = runner.invoke(app, ["model", "simulate", "--duration", "0.3", "--output", str(out)])
    assert again.exit_code != 0 and "already exists" in again.stderr
    bad = runner.invoke(app, ["model", "simulate", "--coupler", "balsa", "--output", str(tmp_path / "x.h5")])
    assert bad.exit_code == 2 and "unknown coupler" in bad.stderr
