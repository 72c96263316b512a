"""The rig's four sensors as seen through the DAQ's 16-bit ADC.

Each sensor turns raw ADC counts into a physical quantity with a linear calibration
``physical = scale * counts + offset`` (so sessions can store raw counts plus two numbers and be
recalibrated later), knows the inverse (the simulated devices use it to produce counts), and
runs start-up health checks on a short stretch of data.

The ADC is offset binary: ``volts = (counts - 32768) * range_V / 65536`` with ``range_V = 20`` (±10 V),
so one count is 20 V / 65536 = 305.18 µV, count 32768 is 0 V, count 0 is -10 V and count 65535 is
+10 V - 1 count. Inputs beyond the rails are clipped to count 0 / 65535 ("saturation").

Health checks (:meth:`Sensor.health_check`) run on the first stretch of an acquisition. They
*warn* (return one-line messages, see :func:`warn_health`) for findings worth a look and *refuse*
(raise :class:`labrig.errors.DeviceError`) when the data would be useless:

=====================================================  ========================================  =======
finding                                                threshold                                 action
=====================================================  ========================================  =======
samples saturated (ADC rail; accelerometer: also       > :data:`SATURATION_WARN_FRACTION` (1 %)  warn
beyond its own ``range_g``)                            > :data:`SATURATION_REFUSE_FRACTION`      refuse
                                                       (50 %)
channel dead / constant                                not one count of change over              refuse
                                                       >= :data:`DEAD_MIN_SAMPLES` (64) samples
accelerometer mean far from zero (bias fault,          abs(mean) > :data:`ACCEL_BIAS_WARN_FRACTION`  warn
wrong ``zero_offset_V``)                               × ``range_g`` (10 %, 50 g by default)
tachometer reads backwards (polarity)                  mean crank speed < -:data:`TACH_REVERSED_WARN_RPM`  warn
                                                       (5 rpm)
motor current negative on average                      mean < -:data:`CURRENT_NEGATIVE_WARN_A` (0.5 A)  warn
strain amplifier output far from zero (bridge out      abs(median) > ``max_imbalance_V`` (2 V)   warn
of balance)
=====================================================  ========================================  =======
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np

from labrig.errors import ConfigError, DeviceError
from labrig.rig import PULLEY_RATIO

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

#: bridge types the strain analysis knows (``labrig.analysis.signals.strain.BRIDGES``)
BRIDGE_TYPES = ("quarter", "half-axial", "half-bending", "full-bending")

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


@dataclass(frozen=True)
class Accelerometer(Sensor):
    """Analog (IEPE-conditioned) accelerometer on the follower near the clearance joint.

    Parameters
    ----------
    sensitivity_V_per_g : float
        Output per g (V/g); 10 mV/g suits the ~150 g impacts at 554 rpm (±1000 g on the ±10 V ADC).
        Negative reverses the axis.
    zero_offset_V : float
        Output at zero acceleration (V).
    range_g : float
        The accelerometer's own measuring range (g); readings beyond it are flagged as saturated.
    """

    sensitivity_V_per_g: float = 0.010
    zero_offset_V: float = 0.0
    range_g: float = 500.0

    channel: ClassVar[str] = "accel"
    physical_name: ClassVar[str] = "accel_m_s2"
    units: ClassVar[str] = "m/s^2"
    parameter_units: ClassVar[dict[str, str]] = {"sensitivity_V_per_g": "V/g", "zero_offset_V": "V", "range_g": "g"}

    def _validate(self) -> None:
        self._require_nonzero("sensitivity_V_per_g")
        self._require_positive("range_g")
        super()._validate()

    def _volts_scale_offset(self) -> tuple[float, float]:
        a = G0 / self.sensitivity_V_per_g
        return a, -a * self.zero_offset_V

    def saturated(self, counts: np.ndarray) -> np.ndarray:
        """True where the ADC sat on a rail or the reading is beyond the accelerometer's ``range_g``."""
        over_range = np.abs(self.to_physical(counts)) > self.range_g * G0
        return super().saturated(counts) | over_range

    def _saturation_reason(self, rail_fraction: float, fraction: float) -> str:
        if rail_fraction >= fraction:
            return "at the ADC rail"
        return f"at the ADC rail or beyond the accelerometer's ±{self.range_g:g} g range"

    def _saturation_advice(self) -> str:
        return "use a less sensitive accelerometer (sensitivity_V_per_g) or check its mounting and cable"

    def _specific_checks(self, counts: np.ndarray, name: str) -> list[str]:
        mean_g = float(np.mean(self.to_physical(counts))) / G0
        if abs(mean_g) > ACCEL_BIAS_WARN_FRACTION * self.range_g:
            return [f"{name}: mean reading {mean_g:+.1f} g at start-up — the accelerometer's zero is off; check "
                    f"zero_offset_V ({self.zero_offset_V:g} V) and the IEPE bias / signal conditioner"]
        return []


@dataclass(frozen=True)
class Tachometer(Sensor):
    """DC tacho generator on the motor shaft; the channel is converted to *crank* rpm.

    The tacho measures motor rpm (``volts * 1000 / volts_per_krpm``); the crank turns
    ``pulley_ratio`` times slower. The once-per-revolution crank index pulse arrives on bit
    ``index_bit`` of the DAQ's digital channel (:class:`DigitalChannel`) and is recorded as events.

    Parameters
    ----------
    volts_per_krpm : float
        Tacho constant after the divider (V per 1000 motor rpm). Negative reverses the polarity.
    pulley_ratio : float
        Motor rpm / crank rpm (3 on the rig).
    index_bit : int
        Bit of the DAQ's digital channel carrying the crank index pulse (0..15).
    """

    volts_per_krpm: float = 3.0
    pulley_ratio: float = PULLEY_RATIO
    index_bit: int = 0

    channel: ClassVar[str] = "tach"
    physical_name: ClassVar[str] = "crank_speed_rpm"
    units: ClassVar[str] = "rpm"
    parameter_units: ClassVar[dict[str, str]] = {"volts_per_krpm": "V per 1000 motor rpm", "pulley_ratio": "-",
                                                 "index_bit": "bit number"}

    def _validate(self) -> None:
        self._require_nonzero("volts_per_krpm")
        if not self.pulley_ratio > 0:
            raise ConfigError("Tachometer: pulley_ratio must be positive (motor rpm / crank rpm, 3 on the rig)")
        if not 0 <= self.index_bit <= 15:
            raise ConfigError(f"Tachometer: index_bit must be a bit of the 16-bit digital word (0..15), got {self.index_bit}")
        super()._validate()

    def _volts_scale_offset(self) -> tuple[float, float]:
        return 1000.0 / self.volts_per_krpm / self.pulley_ratio, 0.0

    def volts_to_motor_rpm(self, volts: np.ndarray) -> np.ndarray:
        """Tacho voltage → motor rpm."""
        return np.asarray(volts, dtype=np.float64) * 1000.0 / self.volts_per_krpm

    def motor_rpm_from_counts(self, counts: np.ndarray) -> np.ndarray:
        """Raw counts → motor rpm."""
        return self.volts_to_motor_rpm(self.adc.counts_to_volts(counts))

    def motor_rpm(self, crank_rpm: np.ndarray) -> np.ndarray:
        """Crank rpm → motor rpm (times the pulley ratio)."""
        return np.asarray(crank_rpm, dtype=np.float64) * self.pulley_ratio

    def crank_rpm(self, motor_rpm: np.ndarray) -> np.ndarray:
        """Motor rpm → crank rpm (divided by the pulley ratio)."""
        return np.asarray(motor_rpm, dtype=np.float64) / self.pulley_ratio

    def index_channel(self) -> "DigitalChannel":
        """The digital channel decoder for this tacho's crank index bit."""
        return DigitalChannel(index_bit=self.index_bit)

    @staticmethod
    def crank_rpm_from_index(edge_samples: np.ndarray, sample_period_s: float) -> np.ndarray:
        """Mean crank speed (rpm) over each revolution between consecutive index pulses.

        Parameters
        ----------
        edge_samples : sample indices of the index pulse's rising edges (increasing)
        sample_period_s : the DAQ's sample period (s)

        Returns
        -------
        ndarray, one shorter than ``edge_samples``
        """
        edges = np.asarray(edge_samples, dtype=np.float64)
        return 60.0 / (np.diff(edges) * sample_period_s)

    def _saturation_advice(self) -> str:
        return "the speed exceeds the tacho range; check volts_per_krpm and the divider"

    def _specific_checks(self, counts: np.ndarray, name: str) -> list[str]:
        mean_rpm = float(np.mean(self.to_physical(counts)))
        if mean_rpm < -TACH_REVERSED_WARN_RPM:
            return [f"{name}: crank speed reads {mean_rpm:.1f} rpm — the tacho polarity is reversed; swap its leads "
                    "or give volts_per_krpm a negative sign"]
        return []


@dataclass(frozen=True)
class MotorCurrentSensor(Sensor):
    """Hall-effect current sensor on the motor supply.

    Parameters
    ----------
    sensitivity_V_per_A : float
        Output per ampere (V/A). Negative reverses the direction.
    zero_offset_V : float
        Output at zero current (V), measured with the motor at rest (:meth:`zeroed`).
    """

    sensitivity_V_per_A: float = 0.100
    zero_offset_V: float = 2.5

    channel: ClassVar[str] = "current"
    physical_name: ClassVar[str] = "current_A"
    units: ClassVar[str] = "A"
    parameter_units: ClassVar[dict[str, str]] = {"sensitivity_V_per_A": "V/A", "zero_offset_V": "V"}

    def _validate(self) -> None:
        self._require_nonzero("sensitivity_V_per_A")
        super()._validate()

    def _volts_scale_offset(self) -> tuple[float, float]:
        a = 1.0 / self.sensitivity_V_per_A
        return a, -a * self.zero_offset_V

    def zeroed(self, rest_counts: np.ndarray) -> "MotorCurrentSensor":
        """Return a copy whose zero offset is the mean output (V) measured with the motor at rest.

        Raises
        ------
        DeviceError
            No samples, or samples on an ADC rail (the mean would be wrong).
        """
        rest_counts = np.asarray(rest_counts)
        if not rest_counts.size:
            raise DeviceError("current: no samples to zero the Hall sensor from; record a stretch with the motor at rest")
        if Sensor.saturated(self, rest_counts).any():
            raise DeviceError("current: the Hall sensor's rest output sits on an ADC rail; check its supply and wiring "
                              "before zeroing")
        rest_V = float(np.mean(self.adc.counts_to_volts(rest_counts)))
        return replace(self, zero_offset_V=rest_V)

    def _saturation_advice(self) -> str:
        return "check the Hall sensor's supply, zero_offset_V and current range"

    def _specific_checks(self, counts: np.ndarray, name: str) -> list[str]:
        mean_A = float(np.mean(self.to_physical(counts)))
        if mean_A < -CURRENT_NEGATIVE_WARN_A:
            return [f"{name}: mean motor current reads {mean_A:.2f} A — the Hall sensor is reversed or its zero is "
                    f"wrong; re-zero at rest (zero_offset_V = {self.zero_offset_V:g} V) or flip sensitivity_V_per_A"]
        return []


@dataclass(frozen=True)
class StrainBridgeAmplifier(Sensor):
    """Half-bridge strain-gauge amplifier on the coupler (one gauge per face, bending).

    The channel is the amplifier's output voltage; the bridge constants are recorded so analysis can
    convert to microstrain (``labrig.analysis.signals.strain``, see :meth:`bridge_config`).

    Parameters
    ----------
    excitation_V : float            bridge excitation (V)
    gain : float                    amplifier gain (V/V)
    gauge_factor : float            gauge factor (-)
    gauge_resistance_ohm : float    nominal gauge resistance (ohm)
    lead_resistance_ohm : float     resistance of one lead wire (ohm)
    bridge : str                    bridge type, ``"half-bending"`` on the rig (one of :data:`BRIDGE_TYPES`)
    zero_offset_V : float           amplifier output at zero strain (V)
    max_imbalance_V : float         start-up output beyond which the bridge counts as out of balance (V)
    """

    excitation_V: float = 5.0
    gain: float = 500.0
    gauge_factor: float = 2.0
    gauge_resistance_ohm: float = 350.0
    lead_resistance_ohm: float = 0.0
    bridge: str = "half-bending"
    zero_offset_V: float = 0.0
    max_imbalance_V: float = 2.0

    channel: ClassVar[str] = "strain_bridge"
    physical_name: ClassVar[str] = "strain_bridge_V"
    units: ClassVar[str] = "V"
    parameter_units: ClassVar[dict[str, str]] = {
        "excitation_V": "V", "gain": "V/V", "gauge_factor": "-", "gauge_resistance_ohm": "ohm",
        "lead_resistance_ohm": "ohm", "bridge": "", "zero_offset_V": "V", "max_imbalance_V": "V",
    }

    def _validate(self) -> None:
        self._require_positive("excitation_V", "gain", "gauge_factor", "gauge_resistance_ohm", "max_imbalance_V")
        self._require_positive("lead_resistance_ohm", allow_zero=True)
        if self.bridge not in BRIDGE_TYPES:
            raise ConfigError(f"StrainBridgeAmplifier: unknown bridge {self.bridge!r}; use one of {', '.join(BRIDGE_TYPES)}")
        super()._validate()

    def _volts_scale_offset(self) -> tuple[float, float]:
        return 1.0, 0.0

    def bridge_config(self, poisson_ratio: float = 0.3):
        """The bridge as :class:`labrig.analysis.signals.strain.BridgeConfig` (for ``volts_to_microstrain``)."""
        from labrig.analysis.signals.strain import BridgeConfig

        return BridgeConfig(bridge=self.bridge, excitation_V=self.excitation_V, gain=self.gain,
                            gauge_factor=self.gauge_factor, gauge_resistance_ohm=self.gauge_resistance_ohm,
                            lead_resistance_ohm=self.lead_resistance_ohm, poisson_ratio=poisson_ratio)

    def _saturation_advice(self) -> str:
        return "lower the amplifier gain or re-balance (zero) the bridge"

    def _specific_checks(self, counts: np.ndarray, name: str) -> list[str]:
        level = float(np.median(self.to_physical(counts)))
        if abs(level) > self.max_imbalance_V:
            return [f"{name}: amplifier output sits at {level:+.2f} V at start-up (limit ±{self.max_imbalance_V:g} V) "
                    "— the bridge is far out of balance; re-balance (zero) the amplifier or check the gauge wiring"]
        return []


SENSOR_CLASSES: dict[str, type[Sensor]] = {
    cls.__name__: cls for cls in (Accelerometer, Tachometer, MotorCurrentSensor, StrainBridgeAmplifier)
}


@dataclass(frozen=True)
class DigitalChannel:
    """The DAQ's digital input word, sampled with the analog channels (bit 0: crank index pulse)."""

    index_bit: int = 0

    channel: ClassVar[str] = "digital"

    def __post_init__(self) -> None:
        if isinstance(self.index_bit, bool) or not isinstance(self.index_bit, (int, np.integer)) \
                or not 0 <= self.index_bit <= 15:
            raise ConfigError(f"DigitalChannel: index_bit must be a bit of the 16-bit word (0..15), got {self.index_bit!r}")
        object.__setattr__(self, "index_bit", int(self.index_bit))

    def describe(self) -> dict[str, Any]:
        return {"name": "digital", "physical_name": "digital_bits", "units": "1", "scale": 1.0, "offset": 0.0,
                "sensor": "DigitalChannel", "calibration": {"index_bit": self.index_bit}}

    def rising_edges(self, words: np.ndarray, previous_word: int = 0) -> np.ndarray:
        """Indices (into ``words``) where the index bit goes from 0 to 1.

        ``previous_word`` is the digital word of the sample just before ``words`` (the last sample of
        the previous block), so an edge on a block boundary is found exactly once.
        """
        bit = (np.asarray(words, dtype=np.uint16) >> self.index_bit) & 1
        if not bit.size:
            return np.zeros(0, dtype=np.intp)
        before = np.empty_like(bit)
        before[0] = (int(previous_word) >> self.index_bit) & 1
        before[1:] = bit[:-1]
        return np.flatnonzero((bit == 1) & (before == 0))


def default_sensors() -> dict[str, Sensor]:
    """The rig's default sensor set, keyed by channel name."""
    return {s.channel: s for s in (Accelerometer(), Tachometer(), MotorCurrentSensor(), StrainBridgeAmplifier())}


def _merge_calibration(device_cal: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Device calibration (derived keys dropped) updated by an override table (``adc`` merged key-wise)."""
    merged = {k: v for k, v in device_cal.items() if k not in DERIVED_KEYS}
    for key, value in override.items():
        if key == "adc" and isinstance(value, Mapping) and isinstance(merged.get("adc"), Mapping):
            merged["adc"] = {**merged["adc"], **value}
        else:
            merged[key] = value
    return merged


def sensors_from_identification(channels: list[dict], overrides: Mapping[str, Mapping] | None = None, *,
                                check_unknown_overrides: bool = True) -> dict[str, Sensor]:
    """Build sensors from an identify reply's channel list, then apply per-channel calibration overrides.

    Parameters
    ----------
    channels : the ``channels`` list of an identify reply (name, sensor, calibration, optionally units)
    overrides : ``{channel name: {parameter: value}}`` from the rig config's ``[calibration.<channel>]``
    check_unknown_overrides : refuse overrides for channels this device does not have (turn off when the
        overrides cover several streams and the caller checks them against all of them)

    Returns
    -------
    dict of channel name → Sensor (the digital channel is not included)

    Raises
    ------
    DeviceError
        A channel without a name, a duplicate name, an unknown sensor kind, a calibration the sensor
        rejects, or units that differ from the sensor's.
    ConfigError
        An override the sensor rejects, or one for a channel the device does not have.
    """
    overrides = dict(overrides or {})
    out: dict[str, Sensor] = {}
    digital: set[str] = set()
    for ch in channels:
        name = ch.get("name") if isinstance(ch, Mapping) else None
        if not isinstance(name, str) or not name:
            raise DeviceError(f"device reports a channel without a name ({ch!r}); firmware too old for labrig?")
        if name in out or name in digital:
            raise DeviceError(f"device reports channel {name!r} twice; each channel needs a distinct name")
        kind = ch.get("sensor")
        if kind == "DigitalChannel":
            digital.add(name)
            continue
        cls = SENSOR_CLASSES.get(kind) if isinstance(kind, str) else None
        if cls is None:
            raise DeviceError(
                f"device reports channel {name!r} with unknown sensor {kind!r}; labrig knows {sorted(SENSOR_CLASSES)}"
            )
        units = ch.get("units")
        if units is not None and units != cls.units:
            raise DeviceError(f"device reports channel {name!r} ({kind}) in {units!r}, but labrig's {kind} gives "
                              f"{cls.units!r}; check the device's channel table")
        device_cal = ch.get("calibration", {})
        try:
            sensor = cls.from_calibration(device_cal)
        except ConfigError as exc:
            raise DeviceError(f"device channel {name!r}: {exc}") from None
        if name in overrides:
            table = overrides[name]
            if not isinstance(table, Mapping):
                raise ConfigError(f"rig config [calibration.{name}] must be a table of parameters, got {table!r}")
            try:
                sensor = cls.from_calibration(_merge_calibration(device_cal, table))
            except ConfigError as exc:
                raise ConfigError(f"rig config [calibration.{name}]: {exc}") from None
        out[name] = sensor
    unknown = set(overrides) - set(out)
    if check_unknown_overrides and unknown & digital:
        raise ConfigError(f"rig config calibrates the digital channel {sorted(unknown & digital)}; its index bit comes "
                          "from the device and cannot be overridden — remove that [calibration] table")
    if check_unknown_overrides and unknown:
        raise ConfigError(f"rig config calibrates channel(s) {sorted(unknown)} that the device does not have: {sorted(out)}")
    return out


def warn_health(problems: list[str]) -> None:
    """Issue each health-check message as a :class:`HealthWarning`."""
    for p in problems:
        warnings.warn(p, HealthWarning, stacklevel=2)
