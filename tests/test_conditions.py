"""`Conditions` is the only validator of speed, clearance and coupler (issue 10).

Every bad value is refused with the same message from the four places a person can type it: the command
line (`labrig acquire --speed`), a rig.toml (`labrig acquire --config`), a sim:// URL (`labrig acquire
--port sim://...`) and `labrig simulate-device`. Only the prefix (where the value came from) differs; the
rest is the message of `labrig.rig.Conditions` itself, computed here from the value.
"""
from __future__ import annotations

import math
import urllib.parse

import pytest
from typer.testing import CliRunner

from labrig.cli import app
from labrig.config import RigConfig, load_config
from labrig.drivers.simulator import SimConfig
from labrig.errors import ConfigError, UsageError
from labrig.rig import CONDITION_FIELDS, NOMINAL_CONDITIONS, Conditions, clip

runner = CliRunner()
BIG = "9" * 5001  # a 5001-digit integer (Python refuses str <-> int beyond 4300 digits)

#: (field, text as typed on the command line / in a URL, TOML literal, the Python value a TOML file gives)
CASES = [
    ("speed_rpm", "nan", "nan", math.nan),
    ("speed_rpm", "inf", "inf", math.inf),
    ("speed_rpm", "-inf", "-inf", -math.inf),
    ("speed_rpm", "1e308", "1e308", 1e308),
    ("speed_rpm", "-1", "-1", -1),
    ("speed_rpm", "0", "0", 0),
    ("speed_rpm", "5000", "5000", 5000),
    ("speed_rpm", "2000.001", "2000.001", 2000.001),
    ("speed_rpm", BIG, BIG, 10**5001 - 1),
    ("speed_rpm", "fast", '"fast"', "fast"),
    ("clearance_mm", "nan", "nan", math.nan),
    ("clearance_mm", "inf", "inf", math.inf),
    ("clearance_mm", "1e308", "1e308", 1e308),
    ("clearance_mm", "-1", "-1", -1),
    ("clearance_mm", "5000", "5000", 5000),
    ("clearance_mm", BIG, BIG, 10**5001 - 1),
    ("clearance_mm", "wide", '"wide"', "wide"),
    ("coupler", "wood-9mm", '"wood-9mm"', "wood-9mm"),
    ("coupler", "STEEL-5MM", '"STEEL-5MM"', "STEEL-5MM"),
]
FLAG = {"speed_rpm": "--speed", "clearance_mm": "--clearance", "coupler": "--coupler"}
URL_KEY = {"speed_rpm": "speed", "clearance_mm": "clearance", "coupler": "coupler"}


def _conditions_message(field: str, value) -> str:
    """What Conditions itself says about the value (no prefix)."""
    with pytest.raises(ConfigError) as err:
        Conditions(**{field: value})
    return str(err.value)


def _refusal(args: list[str]) -> str:
    """Run the CLI; it must refuse with exit 2 and one line; returns that line without 'labrig: error: '."""
    result = runner.invoke(app, args)
    assert result.exit_code == 2, (args[:3], result.output)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("labrig: error: "), result.stderr
    assert "Traceback" not in result.output and "internal error" not in result.output
    assert len(lines[0]) < 400  # a 5001-digit value does not make a 5000-character message
    return lines[0].removeprefix("labrig: error: ")


@pytest.mark.parametrize("field, text, toml, value", CASES, ids=[f"{c[0]}={c[1][:8]}" for c in CASES])
def test_every_source_refuses_with_the_conditions_message(field, text, toml, value, tmp_path):
    expected = _conditions_message(field, value)
    out = tmp_path / "never.h5"
    rig_toml = tmp_path / "rig.toml"
    rig_toml.write_text(f"[rig]\n{field} = {toml}\n", encoding="utf-8")
    url = "sim://rig?" + urllib.parse.urlencode({URL_KEY[field]: text, "rate": "max"})
    got = {
        "--option": _refusal(["acquire", FLAG[field], text, "--samples", "100", "-o", str(out), "--no-progress"]),
        "rig.toml": _refusal(["acquire", "--config", str(rig_toml), "--samples", "100", "-o", str(out)]),
        "sim://": _refusal(["acquire", "--port", url, "--samples", "100", "-o", str(out), "--no-progress"]),
        "simulate-device": _refusal(["simulate-device", FLAG[field], text, "--duration", "1"]),
    }
    assert got["--option"] == f"{FLAG[field]}: {expected}"
    assert got["rig.toml"] == f"{rig_toml}: {expected}"
    assert got["sim://"] == f"{clip(url)}: {expected}"
    assert got["simulate-device"] == f"{FLAG[field]}: {expected}"
    assert not out.exists()


def test_the_library_paths_use_the_same_rules():
    """SimConfig, RigConfig and load_config hold a Conditions; none of them validates the values itself."""
    for field, text, _, value in CASES:
        expected = _conditions_message(field, value)
        with pytest.raises(ConfigError) as err:
            SimConfig.from_url("sim://rig?" + urllib.parse.urlencode({URL_KEY[field]: text}))
        assert str(err.value).endswith(": " + expected)
        with pytest.raises(ConfigError) as err:
            RigConfig(source="x.toml").with_conditions(**{field: text})
        assert str(err.value) == "x.toml: " + expected
    assert SimConfig.from_url("sim://rig?speed=415&clearance=0.5").conditions == Conditions(415, 0.5)
    with pytest.raises(UsageError, match="known conditions"):
        SimConfig(conditions=Conditions.unknown())


def test_the_edges_of_the_ranges_are_accepted(tmp_path):
    for values in ({"speed_rpm": 2000}, {"speed_rpm": 1e-3}, {"clearance_mm": 0}, {"clearance_mm": 2.0}):
        c = Conditions(**values)
        assert SimConfig.from_url(SimConfig(conditions=c).to_url()).conditions == c  # the URL round-trips
    f = tmp_path / "rig.toml"
    f.write_text("[rig]\nspeed_rpm = 554\nclearance_mm = 0.5\n", encoding="utf-8")
    cfg = load_config(f)
    assert cfg.conditions == Conditions(554, 0.5) and cfg.stated == {"speed_rpm", "clearance_mm"}


def test_a_config_is_never_modified_by_an_acquisition(tmp_path):
    from labrig.acquisition import acquire

    cfg = RigConfig(conditions=Conditions(415, 0.5, "aluminium-4mm"), operator="Ada")
    result = acquire(simulate=True, rate="max", n_samples=2048, output=tmp_path / "s.h5", config=cfg,
                     speed_rpm=554, operator="Bob", handle_signals=False)
    assert cfg.conditions == Conditions(415, 0.5, "aluminium-4mm") and cfg.operator == "Ada"
    from labrig.session import open_session

    with open_session(result.path) as s:
        assert s.conditions == {"speed_rpm": 554.0, "clearance_mm": 0.5, "coupler": "aluminium-4mm"}
        assert s.operator == "Bob"


def test_unknown_conditions_only_when_asked_for():
    with pytest.raises(ConfigError):
        Conditions(speed_rpm=None)
    u = Conditions.unknown()
    assert not u.known and u.as_dict() == dict.fromkeys(CONDITION_FIELDS)
    assert math.isnan(u.crank_rad_s) and u.label() == "unknownrpm_unknownmm_unknown-coupler"
    partial = Conditions.from_record({"speed_rpm": 415}, where="s.h5")
    assert partial.speed_rpm == 415 and partial.coupler is None and not partial.known
    with pytest.raises(ConfigError, match="^s.h5: speed must be"):
        Conditions.from_record({"speed_rpm": "fast"}, where="s.h5")
    assert Conditions.from_record(NOMINAL_CONDITIONS.as_dict(), where="s.h5") == NOMINAL_CONDITIONS
