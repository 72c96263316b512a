"""Rig configuration TOML: the documented example loads, every error is a one-line ConfigError naming the file."""
from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

import labrig.config as config_module
from labrig.config import (
    CLEARANCES_MM,
    COUPLERS,
    DEFAULT_CLEARANCE_MM,
    DEFAULT_COUPLER,
    DEFAULT_SPEED_RPM,
    NOMINAL_SPEEDS_RPM,
    SAMPLE_PERIOD_NS,
    SAMPLE_PERIOD_S,
    RigConfig,
    check_conditions,
    load_config,
)
from labrig.drivers.sensors import G0, sensors_from_identification
from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.errors import ConfigError, UsageError

FULL = """\
[rig]
speed_rpm = 554
clearance_mm = 0.5
coupler = "aluminium-3mm"

[mechanism]
I3 = 3.42e-3
L2 = 0.1

[calibration.accel]
sensitivity_V_per_g = 0.0102
zero_offset_V = -0.004

[calibration.accel.adc]
range_V = 20.0

[calibration.current]
zero_offset_V = 2.47

[calibration.strain_bridge]
gain = 1000
bridge = "half-bending"

[calibration.accel2]        # a second stream's channel: checked at identification
range_g = 50.0

[[streams]]
url = "/dev/ttyUSB0"

[[streams]]
url = "sim://rig?seed=2"

[session]
operator = "A. Researcher"
notes = "run 3, new journal"
output_dir = "sessions/2026"
"""


def _write(tmp_path: Path, text: str, name: str = "rig.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _docstring_example() -> str:
    doc = config_module.__doc__
    block = doc.split("Example ``rig.toml``::", 1)[1]
    lines = []
    for line in block.splitlines()[1:]:
        if line and not line.startswith("    "):
            break
        lines.append(line)
    return textwrap.dedent("\n".join(lines)).strip() + "\n"


def test_the_example_in_the_module_docstring_loads(tmp_path):
    text = _docstring_example()
    assert "[calibration.accel]" in text and "[[streams]]" in text  # the extraction found the whole example
    cfg = load_config(_write(tmp_path, text))
    assert (cfg.speed_rpm, cfg.clearance_mm, cfg.coupler) == (277.0, 1.0, "steel-5mm")
    assert cfg.mechanism == {"I3": 3.42e-3}
    assert cfg.calibration == {"accel": {"sensitivity_V_per_g": 0.0102}}
    assert cfg.streams == ["/dev/ttyUSB0"]
    assert (cfg.operator, cfg.output_dir) == ("A. Researcher", "sessions")


def test_a_full_config_loads_every_section(tmp_path):
    path = _write(tmp_path, FULL)
    cfg = load_config(path)
    assert isinstance(cfg, RigConfig) and cfg.source == str(path)
    assert (cfg.speed_rpm, cfg.clearance_mm, cfg.coupler) == (554.0, 0.5, "aluminium-3mm")
    assert isinstance(cfg.speed_rpm, float)
    assert cfg.mechanism == {"I3": 3.42e-3, "L2": 0.1}
    assert cfg.calibration["accel"] == {"sensitivity_V_per_g": 0.0102, "zero_offset_V": -0.004, "adc": {"range_V": 20.0}}
    assert cfg.calibration["strain_bridge"] == {"gain": 1000, "bridge": "half-bending"}
    assert cfg.streams == ["/dev/ttyUSB0", "sim://rig?seed=2"]
    assert (cfg.operator, cfg.notes, cfg.output_dir) == ("A. Researcher", "run 3, new journal", "sessions/2026")


def test_the_calibration_reaches_the_sensors(tmp_path):
    cfg = load_config(_write(tmp_path, FULL))
    channels = RigSignals(SimConfig(seed=1)).identification()["channels"]
    per_stream = {k: v for k, v in cfg.calibration.items() if k != "accel2"}
    sensors = sensors_from_identification(channels, per_stream)
    acc = sensors["accel"]
    assert (acc.sensitivity_V_per_g, acc.zero_offset_V) == (0.0102, -0.004)
    assert acc.scale == pytest.approx(20 / 65536 / 0.0102 * G0, rel=1e-12)
    assert sensors["current"].zero_offset_V == 2.47 and sensors["strain_bridge"].gain == 1000.0
    with pytest.raises(ConfigError, match="accel2"):  # the single simulated stream has no accel2
        sensors_from_identification(channels, cfg.calibration)


def test_no_file_gives_the_built_in_defaults():
    cfg = load_config(None)
    assert (cfg.speed_rpm, cfg.clearance_mm, cfg.coupler) == (DEFAULT_SPEED_RPM, DEFAULT_CLEARANCE_MM, DEFAULT_COUPLER)
    assert cfg.streams == [] and cfg.calibration == {} and cfg.source == "built-in defaults"


def test_an_empty_file_gives_the_defaults(tmp_path):
    cfg = load_config(_write(tmp_path, "# nothing\n"))
    assert cfg.speed_rpm == DEFAULT_SPEED_RPM and cfg.output_dir == "sessions"


def test_constants_match_the_architecture():
    assert SAMPLE_PERIOD_NS == 244_000 and SAMPLE_PERIOD_S == pytest.approx(0.000244, rel=1e-15)
    assert 1 / SAMPLE_PERIOD_S == pytest.approx(4098.36, abs=0.01)
    assert COUPLERS == ("steel-5mm", "aluminium-4mm", "aluminium-3mm", "steel-2mm", "steel-1.5mm")
    assert CLEARANCES_MM == (0.0, 0.5, 1.0) and NOMINAL_SPEEDS_RPM == (277.0, 415.0, 554.0)


BAD = [
    ("[rig\n", "is not valid TOML"),
    ("speed_rpm = 277\n[rig]\nspeed_rpm = 300\n", r"unknown section\(s\) \['speed_rpm'\]"),
    ("[rigg]\nspeed_rpm = 277\n", r"unknown section\(s\) \['rigg'\]; known: \['calibration'"),
    ("[rig]\nspeed_rpm = 277\ncolour = 'red'\n", r"unknown key\(s\) \['colour'\] in \[rig\]"),
    ("[session]\noperater = 'Ada'\n", r"unknown key\(s\) \['operater'\] in \[session\]"),
    ("rig = 5\n", r"\[rig\] must be a table"),
    ("[rig]\ncoupler = 'steel-4mm'\n", "unknown coupler 'steel-4mm'; choose one of steel-5mm"),
    ("[rig]\ncoupler = 5\n", "unknown coupler 5"),
    ("[rig]\nspeed_rpm = 0\n", "speed must be a crank speed in rpm between 0 and 2000, got 0"),
    ("[rig]\nspeed_rpm = -277\n", "speed must be"),
    ("[rig]\nspeed_rpm = 2500\n", "speed must be"),
    ("[rig]\nspeed_rpm = 'fast'\n", "speed must be .* got 'fast'"),
    ("[rig]\nspeed_rpm = true\n", "speed must be .* got True"),
    ("[rig]\nspeed_rpm = nan\n", "speed must be"),
    ("[rig]\nclearance_mm = -0.5\n", r"clearance must be 0..2 mm \(sleeve minus journal diameter\), got -0.5"),
    ("[rig]\nclearance_mm = 2.5\n", "clearance must be"),
    ("[rig]\nclearance_mm = '1mm'\n", "clearance must be .* got '1mm'"),
    ("[rig]\nclearance_mm = inf\n", "clearance must be"),
    ("streams = 'COM3'\n", r"streams must be \[\[streams\]\] entries"),
    ("[streams]\nurl = 'COM3'\n", r"streams must be \[\[streams\]\] entries"),
    ("[[streams]]\nport = 'COM3'\n", r"\[\[streams\]\] entry 1 needs a url"),
    ("[[streams]]\nurl = 'COM3'\n[[streams]]\nurl = 5\n", r"\[\[streams\]\] entry 2 needs a url"),
    ("[[streams]]\nurl = ''\n", r"entry 1 needs a url"),
    ("[[streams]]\nurl = 'COM3'\nbaud = 9600\n", r"unknown key\(s\) \['baud'\] in \[\[streams\]\] entry 1"),
    ("[[streams]]\nurl = 'COM3'\n[[streams]]\nurl = 'COM3'\n", r"lists \['COM3'\] more than once"),
    ("[session]\noperator = 5\n", r"\[session\] operator must be text"),
    ("[session]\noutput_dir = ''\n", "output_dir is empty"),
    ("[calibration]\naccel = 0.01\n", r"\[calibration.accel\] must be a table"),
    ("[calibration.accel]\nsensitivity_V_per_gee = 0.01\n", r"\[calibration.accel\]: Accelerometer: unknown calibration "
                                                            r"parameter\(s\) \['sensitivity_V_per_gee'\]"),
    ("[calibration.accel]\nsensitivity_V_per_g = '10 mV'\n", r"sensitivity_V_per_g must be a number \(V/g\)"),
    ("[calibration.tach]\npulley_ratio = 0\n", "pulley_ratio must be positive"),
    ("[calibration.strain_bridge]\nbridge = 'full'\n", "unknown bridge 'full'"),
    ("[calibration.strain_bridge.adc]\nbits = 24\n", "bits must be 1..16"),
    ("[calibration.digital]\nindex_bit = 1\n", "digital channel's index bit comes from the device"),
    ("[mechanism]\nI33 = 1.0\n", r"\[mechanism\]: unknown mechanism parameter\(s\) I33"),
    ("[mechanism]\nI3 = -1.0\n", r"\[mechanism\]: I3 must be >= 0"),
    ("[mechanism]\nL3 = [0.38]\n", r"\[mechanism\] L3 must be a single value"),
    ("[mechanism]\nL3 = 'long'\n", r"\[mechanism\]: .*parameters are numbers in SI units"),
]


@pytest.mark.parametrize("text, needle", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_configs_give_a_one_line_config_error_naming_the_file(tmp_path, text, needle):
    path = _write(tmp_path, text, name="my-rig.toml")
    with pytest.raises(ConfigError, match=needle) as info:
        load_config(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message
    assert isinstance(info.value, UsageError) and info.value.exit_code == 2


def test_a_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=rf"config file {path} not found; pass an existing rig.toml"):
        load_config(path)


def test_a_folder_or_non_utf8_file(tmp_path):
    with pytest.raises(ConfigError, match=rf"config file {tmp_path} cannot be read"):
        load_config(tmp_path)
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes("[session]\noperator = 'Jos\xe9'\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=rf"config file {latin1} is not valid TOML") as info:
        load_config(latin1)
    assert "\n" not in str(info.value)


def test_check_conditions_names_where_the_values_came_from():
    check_conditions(415, 0.5, "steel-2mm")
    with pytest.raises(ConfigError, match="^--speed: speed must be"):
        check_conditions(0, 0.5, "steel-2mm", where="--speed")
    with pytest.raises(ConfigError, match="^options: clearance must be"):
        check_conditions(415, True, "steel-2mm")
    with pytest.raises(ConfigError, match="unknown coupler"):
        check_conditions(415, 0.5, ["steel-2mm"])


def test_rig_config_validate_names_its_source():
    with pytest.raises(ConfigError, match="^recorded session x.h5: unknown coupler"):
        RigConfig(source="recorded session x.h5").with_conditions(coupler="wood")
    assert RigConfig().validate().coupler == DEFAULT_COUPLER


def test_the_toml_example_in_docs_drivers_md_loads(tmp_path):
    doc = (Path(__file__).resolve().parents[1] / "docs" / "drivers.md").read_text(encoding="utf-8")
    example = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    cfg = load_config(_write(tmp_path, example))
    assert (cfg.speed_rpm, cfg.clearance_mm, cfg.coupler) == (415.0, 0.5, "aluminium-4mm")
    assert cfg.calibration["tach"] == {"volts_per_krpm": 2.98} and cfg.streams == ["/dev/ttyUSB0"]
