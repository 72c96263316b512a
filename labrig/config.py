"""Rig configuration: built-in defaults, overridable from a TOML file.

Example ``rig.toml``::

    [rig]
    speed_rpm = 277          # nominal crank speed
    clearance_mm = 1.0       # sleeve minus journal diameter at joint B
    coupler = "steel-5mm"

    [mechanism]              # any labrig.analysis.model.mechanism.Mechanism parameter (SI units)
    I3 = 3.42e-3

    [calibration.accel]      # per channel, any calibration parameter of its sensor
    sensitivity_V_per_g = 0.0102

    [[streams]]              # one DAQ port per stream (default: one simulated DAQ)
    url = "/dev/ttyUSB0"

    [session]
    operator = "A. Researcher"
    output_dir = "sessions"

Every problem is a :class:`labrig.errors.ConfigError` (CLI exit 2) with a one-line message that
starts with the file name. Calibration tables of the standard channels (``accel``, ``tach``,
``current``, ``strain_bridge``) are checked against their sensor here; tables for other channel
names (a second stream's channels) are checked when the devices identify themselves.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labrig.errors import ConfigError, UsageError
from labrig.rig import (CLEARANCES_MM, COUPLER_NAMES, DEFAULT_CLEARANCE_MM, DEFAULT_COUPLER,  # noqa: F401 - re-exported
                        DEFAULT_DURATION_S, DEFAULT_SPEED_RPM, MAX_CLEARANCE_MM, MAX_SPEED_RPM, NOMINAL_SPEEDS_RPM,
                        SAMPLE_PERIOD_NS, SAMPLE_PERIOD_S, Conditions)

COUPLERS = COUPLER_NAMES

_SECTIONS = {"rig", "mechanism", "calibration", "streams", "session"}
_RIG_KEYS = {"speed_rpm", "clearance_mm", "coupler"}
_SESSION_KEYS = {"operator", "notes", "output_dir"}
_STREAM_KEYS = {"url"}


@dataclass
class RigConfig:
    """Everything an acquisition needs besides the command line.

    Attributes
    ----------
    speed_rpm : nominal crank speed (rpm)
    clearance_mm : diametral clearance of joint B (sleeve minus journal diameter, mm)
    coupler : coupler bar name (one of :data:`COUPLERS`)
    mechanism : overrides of :func:`labrig.analysis.model.mechanism.default_mechanism` parameters (SI)
    calibration : ``{channel: {parameter: value}}`` sensor calibration overrides
    streams : DAQ port URLs (empty: one simulated DAQ)
    operator, notes, output_dir : session metadata and where sessions go
    source : where the configuration came from (used in error messages)
    """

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

    @property
    def conditions(self) -> Conditions:
        """The test conditions, validated (ConfigError naming :attr:`source`)."""
        return check_conditions(self.speed_rpm, self.clearance_mm, self.coupler, where=self.source)

    def validate(self) -> "RigConfig":
        """Check the conditions (ConfigError naming :attr:`source`); returns self."""
        _ = self.conditions
        return self


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_conditions(speed_rpm: float, clearance_mm: float, coupler: str, *, where: str = "options") -> Conditions:
    """The :class:`labrig.rig.Conditions` of these values; ConfigError (exit 2) prefixed with ``where``."""
    return Conditions.checked(speed_rpm=speed_rpm, clearance_mm=clearance_mm, coupler=coupler, where=where)


def load_config(path: str | Path | None) -> RigConfig:
    """Read a rig TOML file (None → built-in defaults).

    Raises
    ------
    ConfigError
        Missing/unreadable file, bad TOML, unknown section or key, bad value; the one-line message
        names the file and the problem.
    """
    if path is None:
        return RigConfig().validate()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} not found; pass an existing rig.toml or leave --config out") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        reason = " ".join(str(exc).split())
        raise ConfigError(f"config file {path} is not valid TOML ({reason}); fix the syntax") from None
    except OSError as exc:
        raise ConfigError(f"config file {path} cannot be read ({exc.strerror or exc}); pass a readable rig.toml") from None
    unknown = set(data) - _SECTIONS
    if unknown:
        raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}; known: {sorted(_SECTIONS)}")
    rig = _table(data, "rig", path)
    session = _table(data, "session", path)
    for name, table, keys in (("rig", rig, _RIG_KEYS), ("session", session, _SESSION_KEYS)):
        bad = set(table) - keys
        if bad:
            raise ConfigError(f"{path}: unknown key(s) {sorted(bad)} in [{name}]; known: {sorted(keys)}")
    for key in _SESSION_KEYS & set(session):
        if not isinstance(session[key], str):
            raise ConfigError(f"{path}: [session] {key} must be text (in quotes), got {session[key]!r}")
    if "output_dir" in session and not session["output_dir"].strip():
        raise ConfigError(f"{path}: [session] output_dir is empty; give a folder for the sessions")
    speed = rig.get("speed_rpm", DEFAULT_SPEED_RPM)
    clearance = rig.get("clearance_mm", DEFAULT_CLEARANCE_MM)
    coupler = rig.get("coupler", DEFAULT_COUPLER)
    check_conditions(speed, clearance, coupler, where=str(path))
    mechanism = _table(data, "mechanism", path)
    _check_mechanism(mechanism, coupler, path)
    calibration = _table(data, "calibration", path)
    _check_calibration(calibration, path)
    streams = _streams(data, path)
    cfg = RigConfig(
        speed_rpm=float(speed),
        clearance_mm=float(clearance),
        coupler=coupler,
        mechanism=mechanism,
        calibration=calibration,
        streams=streams,
        operator=session.get("operator", ""),
        notes=session.get("notes", ""),
        output_dir=session.get("output_dir", "sessions"),
        source=str(path),
    )
    return cfg.validate()


def _table(data: dict, name: str, path: Path) -> dict:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: [{name}] must be a table")
    return value


def _streams(data: dict, path: Path) -> list[str]:
    streams = data.get("streams", [])
    if not isinstance(streams, list):
        raise ConfigError(f"{path}: streams must be [[streams]] entries with a url = \"...\" each")
    urls = []
    for i, entry in enumerate(streams, start=1):
        if not isinstance(entry, dict) or not isinstance(entry.get("url"), str) or not entry["url"].strip():
            raise ConfigError(f"{path}: [[streams]] entry {i} needs a url = \"...\" (a serial port or sim:// URL)")
        bad = set(entry) - _STREAM_KEYS
        if bad:
            raise ConfigError(f"{path}: unknown key(s) {sorted(bad)} in [[streams]] entry {i}; known: {sorted(_STREAM_KEYS)}")
        urls.append(entry["url"])
    if len(set(urls)) != len(urls):
        dup = sorted({u for u in urls if urls.count(u) > 1})
        raise ConfigError(f"{path}: [[streams]] lists {dup} more than once; each DAQ port can be one stream only")
    return urls


def _check_mechanism(mechanism: dict, coupler: str, path: Path) -> None:
    """Build the mechanism once so that a bad [mechanism] parameter fails at load time."""
    if not mechanism:
        return
    for key, value in mechanism.items():
        if isinstance(value, (dict, list)):
            raise ConfigError(f"{path}: [mechanism] {key} must be a single value, got {value!r}")
        if _is_number(value) and not math.isfinite(value):
            raise ConfigError(f"{path}: [mechanism] {key} must be finite, got {value!r}")
    from labrig.analysis.model.mechanism import default_mechanism

    try:
        default_mechanism(coupler, **mechanism)
    except UsageError as exc:
        raise ConfigError(f"{path}: [mechanism]: {' '.join(str(exc).split())}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{path}: [mechanism]: {' '.join(str(exc).split())}; parameters are numbers in SI units "
                          "(branch is text)") from None


def _check_calibration(calibration: dict, path: Path) -> None:
    """Each [calibration.<channel>] is a table; those of the standard channels must suit their sensor."""
    from labrig.drivers.sensors import DigitalChannel, default_sensors

    defaults = default_sensors()
    for channel, table in calibration.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [calibration.{channel}] must be a table of parameters")
        if channel == DigitalChannel.channel:
            raise ConfigError(f"{path}: [calibration.{channel}]: the digital channel's index bit comes from the "
                              "device and cannot be calibrated here; remove the table")
        if channel in defaults:
            try:
                defaults[channel].with_calibration(**table)
            except ConfigError as exc:
                raise ConfigError(f"{path}: [calibration.{channel}]: {exc}") from None
