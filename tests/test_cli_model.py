"""`labrig model` CLI (typer CliRunner on a throwaway app) and the mechanism parameter handling behind it."""
from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from labrig.analysis.model.kinematics import crank_grid, follower_point, kinematics, rpm_to_rad_s
from labrig.analysis.model.kinetostatics import kinetostatics
from labrig.analysis.model.mechanism import (COUPLERS, Mechanism, check_consistency, default_mechanism,
                                       load_params_toml, parse_params)
from labrig.cli_model import model_app
from labrig.errors import ModelError, UsageError

app = typer.Typer()
app.add_typer(model_app, name="model")
runner = CliRunner()


def run(*args):
    return runner.invoke(app, ["model", *args])


# ------------------------------------------------------------------ parameters

def test_default_mechanism_is_the_skeleton_default_and_couplers_set_m3_i3():
    assert default_mechanism() == Mechanism(coupler=COUPLERS["steel-5mm"])
    for name, c in COUPLERS.items():
        m = default_mechanism(name)
        # the bar uniform, its end fittings (listed minus plain-bar mass, >= 0) half at each pin
        fit = max(c.mass_kg - c.density_kg_m3 * c.width_m * c.thickness_m * m.L3, 0.0)
        assert m.m3 == c.mass_kg and m.rg3 == pytest.approx(m.L3 / 2)
        assert m.I3 == pytest.approx((c.mass_kg - fit) * m.L3**2 / 12 + fit * (m.L3 / 2) ** 2)
        assert np.isclose(default_mechanism(name, uniform_coupler=True).I3, c.mass_kg * m.L3**2 / 12)
        assert c.youngs_modulus_Pa == (207e9 if c.material == "steel" else 69e9)
    # plain-bar mass of the rigid reference reproduces Table 1's m3 (the width argument)
    assert abs(COUPLERS["steel-5mm"].bar_mass_kg - 0.284) < 1e-3
    # Table 2 mapping: mass rises with areal density rho*t, hardware mass the same within 6 g
    flex = [c for n, c in COUPLERS.items() if n != "steel-5mm"]
    order = sorted(flex, key=lambda c: c.density_kg_m3 * c.thickness_m)
    assert [c.mass_kg for c in order] == sorted(c.mass_kg for c in flex)
    fit = [c.fittings_mass_kg for c in flex]
    assert max(fit) - min(fit) < 0.006


def test_overrides_and_printed_inertias():
    m = default_mechanism("aluminium-3mm", L3=0.4, g=9.81, branch="crossed", b3=0.2, b4=0.1, width_m=0.02)
    assert m.gravity == 9.81 and m.branch == "crossed" and m.rg3 == 0.2
    fit = 0.144 - 2700 * 0.02 * 0.003 * 0.380              # fittings: listed minus the plain bar (380 mm)
    assert np.isclose(m.I3, (0.144 - fit) * 0.4**2 / 12 + fit * 0.2**2) and m.coupler.width_m == 0.02
    # fittings given per pin move the centre of mass toward the heavier one
    h = default_mechanism("steel-2mm", fitting_mass_A_kg=0.02, fitting_mass_B_kg=0.06)
    assert h.rg3 == pytest.approx(((0.201 - 0.08) * 0.19 + 0.06 * 0.38) / 0.201)
    with pytest.raises(UsageError, match="exceed"):
        default_mechanism("steel-2mm", fitting_mass_A_kg=0.2, fitting_mass_B_kg=0.2)
    assert m.spring.b3 == 0.2 and m.spring.k == 279.0
    p = default_mechanism(thesis_printed_inertias=True)
    assert (p.I3, p.I4) == (35e-3, 6e-3)
    assert default_mechanism(thesis_printed_inertias=True, I3=1e-3).I3 == 1e-3
    with pytest.raises(UsageError, match="unknown coupler"):
        default_mechanism("wood-9mm")
    with pytest.raises(UsageError, match="unknown mechanism parameter"):
        default_mechanism(L5=1.0)
    with pytest.raises(UsageError, match="b3 and b4"):
        default_mechanism(b3=0.2)
    with pytest.raises(UsageError):
        default_mechanism(L2=-0.1)


def test_parse_params_and_toml(tmp_path):
    assert parse_params(["I3=3.4e-3", "g=9.81", "branch=crossed", "thesis_printed_inertias=yes"]) == {
        "I3": 3.4e-3, "gravity": 9.81, "branch": "crossed", "thesis_printed_inertias": True}
    assert parse_params({"L1": 0.5}) == {"L1": 0.5}
    for bad in (["I3"], ["I9=1"], ["I3=abc"], ["branch=sideways"], ["g=nan"], ["thesis_printed_inertias=maybe"]):
        with pytest.raises(UsageError):
            parse_params(bad)
    f = tmp_path / "p.toml"
    f.write_text('g = 9.81\nbranch = "crossed"\nI3 = 0.004\n')
    assert load_params_toml(f) == {"gravity": 9.81, "branch": "crossed", "I3": 0.004}
    f.write_text('[mechanism]\nL2 = 0.09\n')
    assert load_params_toml(f) == {"L2": 0.09}
    f.write_text("g = = 1")
    with pytest.raises(UsageError, match="TOML"):
        load_params_toml(f)
    with pytest.raises(UsageError, match="not found"):
        load_params_toml(tmp_path / "missing.toml")


def test_consistency_check_flags_printed_inertias():
    assert check_consistency(default_mechanism()) == []
    w = check_consistency(default_mechanism(thesis_printed_inertias=True))
    assert len(w) == 2 and "I3" in w[0] and "impossible" in w[0] and "I4" in w[1]
    assert any("Grashof" in x for x in check_consistency(default_mechanism(L1=0.7)))
    assert any("differs" in x for x in check_consistency(default_mechanism(I3=5e-3)))


# ------------------------------------------------------------------ commands

def test_kinematics_json_matches_library():
    r = run("kinematics", "--json", "--speed", "415", "--step-deg", "1", "--point-mm", "30")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    mech = default_mechanism()
    kin = kinematics(mech, crank_grid(1.0), rpm_to_rad_s(415))
    acc = follower_point(mech, kin, 0.030)[2]
    assert len(d["omega3_rad_s"]) == 360
    assert np.allclose(d["alpha4_rad_s2"], kin.alpha4)
    assert np.isclose(d["follower_point_accel_max_m_s2"], np.hypot(*acc.T).max())


def test_kinematics_csv_table():
    r = run("kinematics", "--step-deg", "10")
    assert r.exit_code == 0
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith("crank_angle_deg,theta3_deg") and len(lines) == 37
    assert float(lines[2].split(",")[0]) == 10.0


def test_forces_json_and_params_file(tmp_path):
    f = tmp_path / "rig.toml"
    f.write_text("g = 9.81\n")
    r = run("forces", "--json", "--params-file", str(f), "--param", "thesis_printed_inertias=true",
            "--spring", "0.362,0.031")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    mech = default_mechanism(g=9.81, thesis_printed_inertias=True, b3=0.362, b4=0.031)
    ref = kinetostatics(mech, crank_grid(0.4), rpm_to_rad_s(277))
    assert np.isclose(d["max_abs_input_torque_Nm"], np.abs(ref.T2).max())
    assert d["mechanism"]["gravity"] == 9.81 and d["mechanism"]["spring"]["b3_m"] == 0.362
    assert isinstance(d["moment_A_sign_changes_deg"], list) and len(d["moment_A_sign_changes_deg"]) == 2
    assert "impossible" in r.stderr  # consistency warning for the printed inertias


def test_impacts_and_plots(tmp_path):
    r = run("impacts", "--json")
    d = json.loads(r.stdout)
    assert d["impacts_per_revolution"] == len(d["moment_A_sign_changes_deg"]) == 4
    dirs = [i["direction"] for i in d["impacts"]]
    assert dirs.count("negative_to_positive") == dirs.count("positive_to_negative") == 2
    for cmd, name in (("kinematics", "k.png"), ("forces", "f.svg"), ("impacts", "i.pdf")):
        out = tmp_path / name
        r = run(cmd, "--plot", str(out), "--step-deg", "2")
        assert r.exit_code == 0, r.output
        head = out.read_bytes()[:5]
        assert head.startswith({"png": b"\x89PNG", "svg": b"<?xml", "pdf": b"%PDF"}[name[-3:]])


def test_spring_optimise_json():
    r = run("spring-optimise", "--json", "--seed", "0")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert set(d["cases"]) == {"no_spring", "mid_links", "thesis_optimum", "optimum"}
    assert d["cases"]["optimum"]["moment_A_sign_changes_deg"] == []
    assert len(d["cases"]["no_spring"]["moment_A_sign_changes_deg"]) == 4
    assert d["optimum"]["feasible"] is True


@pytest.mark.parametrize("args,exc", [
    (("forces", "--param", "nope=1"), UsageError),
    (("forces", "--param", "I3"), UsageError),
    (("forces", "--spring", "0.1"), UsageError),
    (("forces", "--plot", "out.txt"), UsageError),
    (("kinematics", "--step-deg", "0"), UsageError),
    (("kinematics", "--coupler", "wood"), UsageError),
    (("forces", "--param", "L1=1.0"), ModelError),
    (("spring-optimise", "--sign", "up"), UsageError),
    (("impacts", "--params-file", "/nonexistent/x.toml"), UsageError),
])
def test_errors_are_labrig_errors_with_one_line_messages(args, exc):
    r = run(*args)
    assert r.exit_code != 0
    assert isinstance(r.exception, exc), r.output
    assert "\n" not in str(r.exception)


def test_spring_plot_keeps_every_curve_visible(tmp_path, monkeypatch):
    """The spring figure draws four cases; where two curves coincide (the optimum over the thesis' optimum,
    or any over "no spring"), the one beneath must still show: each case drawn wider than the ones after it
    or in its own dash (the optimum-spring curve once hid the no-spring curve)."""
    import labrig.cli_model as cli_model

    saved = []
    real_save = cli_model._save
    monkeypatch.setattr(cli_model, "_save", lambda fig, plot: (saved.append(fig), real_save(fig, plot)))
    r = CliRunner().invoke(model_app, ["spring-optimise", "--plot", str(tmp_path / "spring.png")])
    assert r.exit_code == 0, r.output
    for ax in saved[0].axes:
        lines = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        assert [ln.get_label() for ln in lines] == ["no spring", "mid links", "thesis optimum", "optimum"]
        widths = [ln.get_linewidth() for ln in lines]
        styles = [ln.get_linestyle() for ln in lines]
        assert widths == sorted(widths, reverse=True) and len(set(widths)) == 4, widths
        assert len(set(styles)) == 4, styles
