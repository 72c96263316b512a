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

import sys
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from labrig.errors import ConfigError, UsageError
from labrig.rig import (CLEARANCES_MM, COUPLER_NAMES, DEFAULT_CLEARANCE_MM, DEFAULT_COUPLER,  # noqa: F401 - re-exported
                        DEFAULT_DURATION_S, DEFAULT_SPEED_RPM, MAX_CLEARANCE_MM, MAX_SPEED_RPM, NOMINAL_SPEEDS_RPM,
                        SAMPLE_PERIOD_NS, SAMPLE_PERIOD_S, CONDITION_FIELDS, NOMINAL_CONDITIONS, Conditions, in_range, shown)

COUPLERS = COUPLER_NAMES

_SECTIONS = {"rig", "mechanism", "calibration", "streams", "session"}
_RIG_KEYS = {"speed_rpm", "clearance_mm", "coupler"}
_SESSION_KEYS = {"operator", "notes", "output_dir"}
_STREAM_KEYS = {"url"}


@dataclass(frozen=True)
class RigConfig:
    """Everything an acquisition needs besides the command line (frozen: derive with :meth:`with_`).

    Attributes
    ----------
    conditions : the test conditions (:class:`labrig.rig.Conditions`, validated when built)
    mechanism : overrides of :func:`labrig.analysis.model.mechanism.default_mechanism` parameters (SI)
    calibration : ``{channel: {parameter: value}}`` sensor calibration overrides
    streams : DAQ port URLs (empty: one simulated DAQ)
    operator, notes, output_dir : session metadata and where sessions go
    source : where the configuration came from (used in error messages)
    stated : which conditions were stated (in the file or by the caller) rather than taken from the
        built-in nominal ones; an acquisition from a real port records the others as unknown
    """

    conditions: Conditions = NOMINAL_CONDITIONS
    mechanism: dict[str, Any] = field(default_factory=dict)
    calibration: dict[str, dict[str, Any]] = field(default_factory=dict)
    streams: list[str] = field(default_factory=list)
    operator: str = ""
    notes: str = ""
    output_dir: str = "sessions"
    source: str = "built-in defaults"
    stated: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        if not isinstance(self.conditions, Conditions):
            raise TypeError(f"RigConfig.conditions must be a labrig.rig.Conditions, got {type(self.conditions).__name__}")

    # read-only views of the conditions (rig.toml's [rig] keys)
    @property
    def speed_rpm(self) -> float | None:
        """Nominal crank speed (rpm)."""
        return self.conditions.speed_rpm

    @property
    def clearance_mm(self) -> float | None:
        """Diametral clearance of joint B (mm)."""
        return self.conditions.clearance_mm

    @property
    def coupler(self) -> str | None:
        """Coupler bar name."""
        return self.conditions.coupler

    def with_(self, **changes: Any) -> "RigConfig":
        """A copy with some fields changed (the caller's config is never modified)."""
        return replace(self, **changes)

    def with_conditions(self, *, where: str | None = None, **values: Any) -> "RigConfig":
        """A copy whose conditions take ``values`` (numbers or typed text; None keeps the value).

        Raises
        ------
        ConfigError
            A bad value, the message prefixed with ``where`` (default: :attr:`source`).
        """
        given = {k: v for k, v in values.items() if v is not None}
        if not given:
            return self
        conditions = Conditions.from_text(where=where or self.source, base=self.conditions, **given)
        return replace(self, conditions=conditions, stated=self.stated | set(given))

    @property
    def recorded_conditions(self) -> Conditions:
        """The conditions as a recording from a real device stores them: those not :attr:`stated` unknown."""
        if self.stated >= set(CONDITION_FIELDS):
            return self.conditions
        return Conditions.from_record({k: v for k, v in self.conditions.as_dict().items() if k in self.stated},
                                      where=self.source)

    def validate(self) -> "RigConfig":
        """The conditions are validated when built; returns self (kept for callers)."""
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
        data = _parse_toml(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} not found; pass an existing rig.toml or leave --config out") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, ValueError) as exc:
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
    conditions = Conditions.checked(where=str(path), **{k: rig.get(k, getattr(NOMINAL_CONDITIONS, k)) for k in CONDITION_FIELDS})
    coupler = conditions.coupler
    mechanism = _table(data, "mechanism", path)
    _check_mechanism(mechanism, coupler, path)
    calibration = _table(data, "calibration", path)
    _check_calibration(calibration, path)
    streams = _streams(data, path)
    cfg = RigConfig(
        conditions=conditions,
        stated=frozenset(_RIG_KEYS & set(rig)),
        mechanism=mechanism,
        calibration=calibration,
        streams=streams,
        operator=session.get("operator", ""),
        notes=session.get("notes", ""),
        output_dir=session.get("output_dir", "sessions"),
        source=str(path),
    )
    return cfg.validate()


def _parse_toml(text: str) -> dict:
    """``tomllib.loads``, also for integers longer than Python's 4300-digit text conversion limit (they reach
    the value checks, which refuse them with the usual message, instead of failing the parse)."""
    try:
        return tomllib.loads(text)
    except ValueError as exc:
        if isinstance(exc, tomllib.TOMLDecodeError) or "integer string conversion" not in str(exc):
            raise
    old = sys.get_int_max_str_digits()
    sys.set_int_max_str_digits(0)
    try:
        return tomllib.loads(text)
    finally:
        sys.set_int_max_str_digits(old)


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
        if _is_number(value) and not in_range(value, -1e12, 1e12):
            raise ConfigError(f"{path}: [mechanism] {key} must be a finite number in SI units (|value| <= 1e12), "
                              f"got {shown(value)}")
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
