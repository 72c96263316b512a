"""Rig configuration: built-in defaults, overridable from a TOML file.

Example ``rig.toml``::

    [rig]
    speed_rpm = 277          # nominal crank speed
    clearance_mm = 1.0       # sleeve minus journal diameter at joint B
    coupler = "steel-5mm"

    [mechanism]              # any labrig.analysis.mechanism.Mechanism parameter (SI units)
    I3 = 3.42e-3

    [calibration.accel]      # per channel, any calibration parameter of its sensor
    sensitivity_V_per_g = 0.0102

    [[streams]]              # one DAQ port per stream (default: one simulated DAQ)
    url = "/dev/ttyUSB0"

    [session]
    operator = "A. Researcher"
    output_dir = "sessions"
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labrig.errors import ConfigError

COUPLERS = ("steel-5mm", "aluminium-4mm", "aluminium-3mm", "steel-2mm", "steel-1.5mm")
CLEARANCES_MM = (0.0, 0.5, 1.0)
DEFAULT_SPEED_RPM = 277.0
DEFAULT_CLEARANCE_MM = 1.0
DEFAULT_COUPLER = "steel-5mm"
DEFAULT_DURATION_S = 1.0
SAMPLE_PERIOD_NS = 244_000
SAMPLE_PERIOD_S = SAMPLE_PERIOD_NS * 1e-9

_SECTIONS = {"rig", "mechanism", "calibration", "streams", "session"}
_RIG_KEYS = {"speed_rpm", "clearance_mm", "coupler"}
_SESSION_KEYS = {"operator", "notes", "output_dir"}


@dataclass
class RigConfig:
    """Everything an acquisition needs besides the command line."""

    speed_rpm: float = DEFAULT_SPEED_RPM
    clearance_mm: float = DEFAULT_CLEARANCE_MM
    coupler: str = DEFAULT_COUPLER
    mechanism: dict[str, Any] = field(default_factory=dict)
    calibration: dict[str, dict[str, Any]] = field(default_factory=dict)
    streams: list[str] = field(default_factory=list)
    operator: str = ""
    notes: str = ""
    output_dir: str = "sessions"
    source: str = "built-in defaults"

    def validate(self) -> "RigConfig":
        check_conditions(self.speed_rpm, self.clearance_mm, self.coupler, where=self.source)
        return self


def check_conditions(speed_rpm: float, clearance_mm: float, coupler: str, *, where: str = "options") -> None:
    """ConfigError (exit 2) for conditions the rig cannot have."""
    if coupler not in COUPLERS:
        raise ConfigError(f"{where}: unknown coupler {coupler!r}; choose one of {', '.join(COUPLERS)}")
    if not isinstance(speed_rpm, (int, float)) or not 0 < speed_rpm <= 2000:
        raise ConfigError(f"{where}: speed must be a crank speed in rpm between 0 and 2000, got {speed_rpm!r}")
    if not isinstance(clearance_mm, (int, float)) or not 0 <= clearance_mm <= 2.0:
        raise ConfigError(f"{where}: clearance must be 0..2 mm (sleeve minus journal diameter), got {clearance_mm!r}")


def load_config(path: str | Path | None) -> RigConfig:
    """Read a rig TOML file (None → built-in defaults). ConfigError names the file and the problem."""
    if path is None:
        return RigConfig().validate()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} not found; pass an existing rig.toml or leave --config out") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} is not valid TOML ({exc}); fix the syntax") from None
    unknown = set(data) - _SECTIONS
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}; known: {sorted(_SECTIONS)}")
    rig = _table(data, "rig", path)
    session = _table(data, "session", path)
    for name, table, keys in (("rig", rig, _RIG_KEYS), ("session", session, _SESSION_KEYS)):
        bad = set(table) - keys
        if bad:
            raise ConfigError(f"{path}: unknown key(s) {sorted(bad)} in [{name}]; known: {sorted(keys)}")
    calibration = _table(data, "calibration", path)
    for channel, table in calibration.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [calibration.{channel}] must be a table of parameters")
    streams = data.get("streams", [])
    if not isinstance(streams, list) or not all(isinstance(s, dict) and isinstance(s.get("url"), str) for s in streams):
        raise ConfigError(f"{path}: [[streams]] entries need a url = \"...\" each")
    cfg = RigConfig(
        speed_rpm=rig.get("speed_rpm", DEFAULT_SPEED_RPM),
        clearance_mm=rig.get("clearance_mm", DEFAULT_CLEARANCE_MM),
        coupler=rig.get("coupler", DEFAULT_COUPLER),
        mechanism=_table(data, "mechanism", path),
        calibration=calibration,
        streams=[s["url"] for s in streams],
        operator=str(session.get("operator", "")),
        notes=str(session.get("notes", "")),
        output_dir=str(session.get("output_dir", "sessions")),
        source=str(path),
    )
    return cfg.validate()


def _table(data: dict, name: str, path: Path) -> dict:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: [{name}] must be a table")
    return value
