"""What every sensor of the rig shares: the DAQ's ADC, the linear calibration, the field checks and the
health-check thresholds (:class:`Adc`, :class:`Sensor`, :func:`warn_health`). The sensor families are
:mod:`labrig.drivers.sensor_types`; :mod:`labrig.drivers.sensors` is the public face (see its docstring for the
calibration model and the table of health checks).
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from labrig.errors import ConfigError, DeviceError


G0 = 9.80665  # standard gravity, m/s^2

#: fraction of saturated samples above which a health check warns
SATURATION_WARN_FRACTION = 0.01
#: fraction of saturated samples above which a health check refuses (DeviceError)
SATURATION_REFUSE_FRACTION = 0.50
#: a channel that does not change by a single count over at least this many samples is refused as dead
DEAD_MIN_SAMPLES = 64
#: accelerometer: warn when the mean reading exceeds this fraction of the sensor's range_g
ACCEL_BIAS_WARN_FRACTION = 0.10
#: tachometer: warn when the mean crank speed is below minus this (rpm): polarity reversed
TACH_REVERSED_WARN_RPM = 5.0
#: motor current: warn when the mean current is below minus this (A): sensor reversed or zero wrong
CURRENT_NEGATIVE_WARN_A = 0.5

#: calibration keys that are derived from the parameters (stored for convenience, never set)
DERIVED_KEYS = ("scale_per_count", "offset")


def _field_kind(f) -> str:
    """'float', 'int', 'str' or 'Adc' for a dataclass field (annotations are strings here)."""
    return f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))


def _check_fields(obj: Any, owner: str) -> None:
    """Type-check (and normalise int → float) the fields of a frozen calibration dataclass.

    Raises ConfigError naming the parameter for a wrong type or a non-finite number.
    """
    units = getattr(obj, "parameter_units", {})
    for f in fields(obj):
        value = getattr(obj, f.name)
        kind = _field_kind(f)
        unit = f" ({units[f.name]})" if f.name in units else ""
        if kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ConfigError(f"{owner}: calibration parameter {f.name} must be a number{unit}, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(f"{owner}: calibration parameter {f.name} must be finite{unit}, got {value!r}")
            object.__setattr__(obj, f.name, value)
        elif kind == "int":
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigError(f"{owner}: calibration parameter {f.name} must be a whole number{unit}, got {value!r}")
            object.__setattr__(obj, f.name, int(value))
        elif kind == "str":
            if not isinstance(value, str):
                raise ConfigError(f"{owner}: calibration parameter {f.name} must be text, got {value!r}")
        elif kind == "Adc":
            if not isinstance(value, Adc):
                raise ConfigError(f"{owner}: adc must be an Adc (or a table with bits and range_V), got {value!r}")


@dataclass(frozen=True)
class Adc:
    """Offset-binary ADC: ``bits`` bits over ``range_V`` volts centred on zero.

    Parameters
    ----------
    bits : int
        Resolution (1..16; counts travel as uint16). The DAQ has 16.
    range_V : float
        Full span of the input (V); 20 V is ±10 V.
    """

    bits: int = 16
    range_V: float = 20.0

    parameter_units: ClassVar[dict[str, str]] = {"bits": "bit", "range_V": "V"}

    def __post_init__(self) -> None:
        _check_fields(self, "Adc")
        if not 1 <= self.bits <= 16:
            raise ConfigError(f"Adc: bits must be 1..16 (counts travel as uint16), got {self.bits}")
        if not self.range_V > 0:
            raise ConfigError(f"Adc: range_V must be a positive span in volts (20 for ±10 V), got {self.range_V}")

    @classmethod
    def from_calibration(cls, calibration: Mapping[str, Any]) -> "Adc":
        """Build from ``{"bits": ..., "range_V": ...}``; unknown keys are a ConfigError."""
        if isinstance(calibration, Adc):
            return calibration
        if not isinstance(calibration, Mapping):
            raise ConfigError(f"Adc: adc must be a table with bits and range_V, got {calibration!r}")
        unknown = sorted(set(calibration) - {f.name for f in fields(cls)})
        if unknown:
            raise ConfigError(f"Adc: unknown parameter(s) {unknown}; known: ['bits', 'range_V']")
        return cls(**calibration)

    @property
    def volts_per_count(self) -> float:
        """Size of one count (V)."""
        return self.range_V / 2**self.bits

    @property
    def zero_count(self) -> int:
        """Count that reads 0 V (mid-scale)."""
        return 2 ** (self.bits - 1)

    @property
    def max_count(self) -> int:
        """Highest count (the positive rail)."""
        return 2**self.bits - 1

    def counts_to_volts(self, counts: np.ndarray) -> np.ndarray:
        """Counts → volts (vectorised, float64)."""
        return (np.asarray(counts, dtype=np.float64) - self.zero_count) * self.volts_per_count

    def volts_to_counts(self, volts: np.ndarray) -> np.ndarray:
        """Quantise volts to the nearest count, clipping at the rails (uint16); see :meth:`quantise`."""
        return self.quantise(np.asarray(volts, dtype=np.float64) / self.volts_per_count + self.zero_count)

    def quantise(self, ideal_counts: np.ndarray) -> np.ndarray:
        """Round ideal (real-valued) counts to the nearest count, clipping at the rails (uint16).

        Raises ValueError for NaN (an ADC cannot deliver it; it would otherwise become an arbitrary count).
        """
        counts = np.rint(np.asarray(ideal_counts, dtype=np.float64))
        if np.isnan(counts).any():
            raise ValueError("cannot quantise NaN volts to ADC counts")
        return np.clip(counts, 0, self.max_count).astype(np.uint16)


class HealthWarning(UserWarning):
    """A start-up health check found something worth a look, but not worth refusing."""


@dataclass(frozen=True)
class Sensor:
    """Base class: a sensor whose output voltage maps linearly to a physical quantity.

    Subclasses define ``channel`` (session channel name), ``physical_name``, ``units``,
    ``parameter_units`` (unit of each calibration parameter) and the volts → physical map through
    :meth:`_volts_scale_offset`. All parameters are validated on construction (ConfigError).
    """

    adc: Adc = field(default_factory=Adc)

    channel: ClassVar[str] = ""
    physical_name: ClassVar[str] = ""
    units: ClassVar[str] = ""
    parameter_units: ClassVar[dict[str, str]] = {}

    def __post_init__(self) -> None:
        _check_fields(self, type(self).__name__)
        self._validate()

    # --- the linear map -------------------------------------------------------------------
    def _volts_scale_offset(self) -> tuple[float, float]:
        """Return (a, b) with physical = a * volts + b."""
        raise NotImplementedError

    @property
    def scale(self) -> float:
        """Physical units per ADC count."""
        a, _ = self._volts_scale_offset()
        return a * self.adc.volts_per_count

    @property
    def offset(self) -> float:
        """Physical value at count 0."""
        a, b = self._volts_scale_offset()
        return b - a * self.adc.zero_count * self.adc.volts_per_count

    def to_physical(self, counts: np.ndarray) -> np.ndarray:
        """Raw counts → physical units (vectorised, float64)."""
        return self.scale * np.asarray(counts, dtype=np.float64) + self.offset

    def counts_affine(self) -> tuple[float, float]:
        """(gain, offset) with ideal counts = gain * physical + offset, before rounding and clipping."""
        a, b = self._volts_scale_offset()
        gain = 1.0 / (a * self.adc.volts_per_count)
        return gain, self.adc.zero_count - b * gain

    def to_counts(self, physical: np.ndarray) -> np.ndarray:
        """Physical units → quantised, clipped counts (what the ADC would deliver)."""
        gain, offset = self.counts_affine()
        return self.adc.quantise(gain * np.asarray(physical, dtype=np.float64) + offset)

    def volts(self, counts: np.ndarray) -> np.ndarray:
        """Raw counts → sensor output voltage at the ADC input (V)."""
        return self.adc.counts_to_volts(counts)

    def saturated(self, counts: np.ndarray) -> np.ndarray:
        """True where the ADC sat on a rail."""
        counts = np.asarray(counts)
        return (counts == 0) | (counts == self.adc.max_count)

    # --- description ----------------------------------------------------------------------
    def calibration(self) -> dict[str, Any]:
        """Calibration parameters (with units in the key names) for session attributes.

        Includes the ADC (``adc``) and the derived ``scale_per_count`` and ``offset``;
        :meth:`from_calibration` accepts the result back.
        """
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "adc"}
        out["adc"] = asdict(self.adc)
        out["scale_per_count"] = self.scale
        out["offset"] = self.offset
        return out

    def describe(self) -> dict[str, Any]:
        """Channel description (name, physical_name, units, scale, offset, sensor, calibration)."""
        return {
            "name": self.channel,
            "physical_name": self.physical_name,
            "units": self.units,
            "scale": float(self.scale),
            "offset": float(self.offset),
            "sensor": type(self).__name__,
            "calibration": self.calibration(),
        }

    # --- health ---------------------------------------------------------------------------
    def health_check(self, counts: np.ndarray, *, name: str | None = None) -> list[str]:
        """Check a short stretch of data taken at start-up.

        Parameters
        ----------
        counts : array of raw counts of this channel
        name : channel name for the messages (default: the sensor's standard channel name)

        Returns
        -------
        list of str
            One-line warnings (milder findings; see the module docstring for the thresholds).

        Raises
        ------
        DeviceError
            The channel is dead (constant) or saturated on more than half of the samples.
        """
        name = name or self.channel
        counts = np.asarray(counts)
        problems: list[str] = []
        if not counts.size:
            return problems
        lo, hi = int(counts.min()), int(counts.max())
        if counts.size >= DEAD_MIN_SAMPLES and lo == hi:
            where = (" (the negative ADC rail)" if lo == 0 else " (the positive ADC rail)" if lo == self.adc.max_count
                     else f" ({float(self.adc.counts_to_volts(lo)):+.4f} V)")
            raise DeviceError(
                f"{name}: channel reads a constant {lo} counts{where} over {counts.size} samples — dead or "
                f"disconnected; check the {type(self).__name__}'s cable, power and the DAQ input"
            )
        rail = (counts == 0) | (counts == self.adc.max_count)
        flagged = self.saturated(counts)
        fraction = float(flagged.mean())
        if fraction > SATURATION_WARN_FRACTION:
            what = self._saturation_reason(float(rail.mean()), fraction)
            message = (f"{name}: {100 * fraction:.1f} % of samples {what} — the input is saturating; "
                       f"{self._saturation_advice()}")
            if fraction > SATURATION_REFUSE_FRACTION:
                raise DeviceError(f"{message} (refusing: more than {100 * SATURATION_REFUSE_FRACTION:.0f} % saturated)")
            problems.append(message)
        problems.extend(self._specific_checks(counts, name))
        return problems

    def _saturation_reason(self, rail_fraction: float, fraction: float) -> str:
        return "at the ADC rail"

    def _saturation_advice(self) -> str:
        return "check the sensor range or amplifier gain"

    def _specific_checks(self, counts: np.ndarray, name: str) -> list[str]:
        """Sensor-specific warnings (subclasses)."""
        return []

    # --- construction from a calibration dict ---------------------------------------------
    @classmethod
    def from_calibration(cls, calibration: Mapping[str, Any]) -> "Sensor":
        """Build from a calibration dict (identify reply, session or TOML).

        The derived ``scale_per_count`` / ``offset`` may be present (as :meth:`calibration` writes
        them) but must agree with the parameters. Unknown keys, wrong types, non-finite or
        out-of-range values are a ConfigError naming the parameter.
        """
        if not isinstance(calibration, Mapping):
            raise ConfigError(f"{cls.__name__}: calibration must be a table of parameters, got {calibration!r}")
        cal = dict(calibration)
        derived = {k: cal.pop(k) for k in DERIVED_KEYS if k in cal}
        adc_cal = cal.pop("adc", None)
        names = {f.name for f in fields(cls)} - {"adc"}
        unknown = set(cal) - names
        if unknown:
            raise ConfigError(
                f"{cls.__name__}: unknown calibration parameter(s) {sorted(unknown)}; known: {sorted(names | {'adc'})}"
            )
        try:
            adc = Adc() if adc_cal is None else Adc.from_calibration(adc_cal)
        except ConfigError as exc:
            raise ConfigError(f"{cls.__name__}: {exc}") from None
        obj = cls(adc=adc, **cal)
        for key, given in derived.items():
            actual = obj.scale if key == "scale_per_count" else obj.offset
            if isinstance(given, bool) or not isinstance(given, (int, float)) or not math.isclose(
                    float(given), actual, rel_tol=1e-6, abs_tol=1e-6 * abs(obj.scale)):
                raise ConfigError(
                    f"{cls.__name__}: {key} = {given!r} disagrees with the parameters (they give {actual!r}); "
                    f"it is derived — set the sensor parameters instead"
                )
        return obj

    def with_calibration(self, **overrides: Any) -> "Sensor":
        """A copy with some calibration parameters changed (validated like :meth:`from_calibration`)."""
        base = {k: v for k, v in self.calibration().items() if k not in DERIVED_KEYS}
        if isinstance(overrides.get("adc"), Mapping):
            overrides = {**overrides, "adc": {**base["adc"], **overrides["adc"]}}
        return type(self).from_calibration({**base, **overrides})

    def _validate(self) -> None:
        a, _ = self._volts_scale_offset()
        if not math.isfinite(a) or a == 0:
            raise ConfigError(f"{type(self).__name__}: calibration gives a zero or infinite scale; check the sensitivity")

    def _require_nonzero(self, *names: str) -> None:
        for n in names:
            if getattr(self, n) == 0:
                raise ConfigError(f"{type(self).__name__}: {n} must not be zero ({self.parameter_units.get(n, '')}); "
                                  "a negative value reverses the polarity")

    def _require_positive(self, *names: str, allow_zero: bool = False) -> None:
        for n in names:
            value = getattr(self, n)
            if not (value >= 0 if allow_zero else value > 0):
                need = "zero or positive" if allow_zero else "positive"
                raise ConfigError(f"{type(self).__name__}: {n} must be {need} ({self.parameter_units.get(n, '')}), "
                                  f"got {value!r}")


def warn_health(problems: list[str]) -> None:
    """Issue each health-check message as a :class:`HealthWarning`."""
    for p in problems:
        warnings.warn(p, HealthWarning, stacklevel=2)
