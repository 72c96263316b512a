"""The rig's four sensors as seen through the DAQ's 16-bit ADC.

Each sensor turns raw ADC counts into a physical quantity with a linear calibration
``physical = scale * counts + offset`` (so sessions can store raw counts plus two numbers and be
recalibrated later), knows the inverse (the simulated devices use it to produce counts), and
runs start-up health checks on a short stretch of data.

The ADC is offset binary: ``volts = (counts - 32768) * range_V / 65536`` with ``range_V = 20`` (±10 V).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np

from labrig.errors import ConfigError, DeviceError

G0 = 9.80665  # standard gravity, m/s^2
PULLEY_RATIO = 3.0  # motor rpm / crank rpm


@dataclass(frozen=True)
class Adc:
    """Offset-binary ADC: ``bits`` bits over ``range_V`` volts centred on zero."""

    bits: int = 16
    range_V: float = 20.0

    @property
    def volts_per_count(self) -> float:
        return self.range_V / 2**self.bits

    @property
    def zero_count(self) -> int:
        return 2 ** (self.bits - 1)

    @property
    def max_count(self) -> int:
        return 2**self.bits - 1

    def counts_to_volts(self, counts: np.ndarray) -> np.ndarray:
        return (np.asarray(counts, dtype=np.float64) - self.zero_count) * self.volts_per_count

    def volts_to_counts(self, volts: np.ndarray) -> np.ndarray:
        """Quantise volts to counts, clipping at the rails (uint16)."""
        counts = np.rint(np.asarray(volts, dtype=np.float64) / self.volts_per_count) + self.zero_count
        return np.clip(counts, 0, self.max_count).astype(np.uint16)


class HealthWarning(UserWarning):
    """A start-up health check found something worth a look, but not worth refusing."""


@dataclass(frozen=True)
class Sensor:
    """Base class: a sensor whose output voltage maps linearly to a physical quantity.

    Subclasses define ``channel`` (session channel name), ``physical_name``, ``units`` and the
    volts → physical map through :meth:`_volts_scale_offset`.
    """

    adc: Adc = field(default_factory=Adc)

    channel: ClassVar[str] = ""
    physical_name: ClassVar[str] = ""
    units: ClassVar[str] = ""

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
        """Raw counts → physical units (vectorised)."""
        return self.scale * np.asarray(counts, dtype=np.float64) + self.offset

    def to_counts(self, physical: np.ndarray) -> np.ndarray:
        """Physical units → quantised, clipped counts (what the ADC would deliver)."""
        a, b = self._volts_scale_offset()
        return self.adc.volts_to_counts((np.asarray(physical, dtype=np.float64) - b) / a)

    def saturated(self, counts: np.ndarray) -> np.ndarray:
        """True where the ADC sat on a rail."""
        counts = np.asarray(counts)
        return (counts == 0) | (counts == self.adc.max_count)

    # --- description ----------------------------------------------------------------------
    def calibration(self) -> dict[str, Any]:
        """Calibration parameters (with units in the key names) for session attributes."""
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

    def health_check(self, counts: np.ndarray) -> list[str]:
        """Return warnings for a short stretch of data taken at start-up (may raise DeviceError)."""
        counts = np.asarray(counts)
        problems = []
        if counts.size and self.saturated(counts).mean() > 0.01:
            problems.append(
                f"{self.channel}: {100 * self.saturated(counts).mean():.1f} % of samples at the ADC rail "
                "— the input is saturating; check the sensor range or amplifier gain"
            )
        return problems

    @classmethod
    def from_calibration(cls, calibration: dict[str, Any]) -> "Sensor":
        """Build from a calibration dict (identify reply or TOML); unknown keys are a ConfigError."""
        names = {f.name for f in fields(cls)}
        cal = dict(calibration)
        cal.pop("scale_per_count", None)
        cal.pop("offset", None)
        adc = cal.pop("adc", None)
        unknown = set(cal) - names
        if unknown:
            raise ConfigError(
                f"{cls.__name__}: unknown calibration parameter(s) {sorted(unknown)}; "
                f"known: {sorted(names - {'adc'})}"
            )
        for key, value in cal.items():
            if not isinstance(value, (int, float, str, bool)):
                raise ConfigError(f"{cls.__name__}: calibration parameter {key} must be a number or text, got {value!r}")
        obj = cls(**cal) if adc is None else cls(adc=Adc(**adc), **cal)
        obj._validate()
        return obj

    def with_calibration(self, **overrides: Any) -> "Sensor":
        return type(self).from_calibration({**self.calibration(), **overrides})

    def _validate(self) -> None:
        a, _ = self._volts_scale_offset()
        if not math.isfinite(a) or a == 0:
            raise ConfigError(f"{type(self).__name__}: calibration gives a zero or infinite scale; check the sensitivity")


@dataclass(frozen=True)
class Accelerometer(Sensor):
    """Analog (IEPE-conditioned) accelerometer on the follower near the clearance joint.

    sensitivity_V_per_g : output per g (V/g); 10 mV/g suits the ~150 g impacts at 554 rpm.
    zero_offset_V       : output at zero acceleration (V).
    range_g             : the accelerometer's own measuring range (g); beyond it data is flagged.
    """

    sensitivity_V_per_g: float = 0.010
    zero_offset_V: float = 0.0
    range_g: float = 500.0

    channel: ClassVar[str] = "accel"
    physical_name: ClassVar[str] = "accel_m_s2"
    units: ClassVar[str] = "m/s^2"

    def _volts_scale_offset(self) -> tuple[float, float]:
        a = G0 / self.sensitivity_V_per_g
        return a, -a * self.zero_offset_V

    def saturated(self, counts: np.ndarray) -> np.ndarray:
        over_range = np.abs(self.to_physical(counts)) > self.range_g * G0
        return super().saturated(counts) | over_range


@dataclass(frozen=True)
class Tachometer(Sensor):
    """DC tacho generator on the motor shaft; the channel is converted to *crank* rpm.

    volts_per_krpm : tacho constant after the divider (V per 1000 motor rpm).
    pulley_ratio   : motor rpm / crank rpm (3 on the rig).
    index_bit      : bit of the DAQ's digital channel carrying the once-per-revolution crank index.
    """

    volts_per_krpm: float = 3.0
    pulley_ratio: float = PULLEY_RATIO
    index_bit: int = 0

    channel: ClassVar[str] = "tach"
    physical_name: ClassVar[str] = "crank_speed_rpm"
    units: ClassVar[str] = "rpm"

    def _volts_scale_offset(self) -> tuple[float, float]:
        return 1000.0 / self.volts_per_krpm / self.pulley_ratio, 0.0

    def motor_rpm(self, crank_rpm: np.ndarray) -> np.ndarray:
        return np.asarray(crank_rpm) * self.pulley_ratio

    def _validate(self) -> None:
        super()._validate()
        if self.pulley_ratio <= 0:
            raise ConfigError("Tachometer: pulley_ratio must be positive (motor rpm / crank rpm, 3 on the rig)")


@dataclass(frozen=True)
class MotorCurrentSensor(Sensor):
    """Hall-effect current sensor on the motor supply.

    sensitivity_V_per_A : output per ampere (V/A).
    zero_offset_V       : output at zero current (V), measured with the motor at rest.
    """

    sensitivity_V_per_A: float = 0.100
    zero_offset_V: float = 2.5

    channel: ClassVar[str] = "current"
    physical_name: ClassVar[str] = "current_A"
    units: ClassVar[str] = "A"

    def _volts_scale_offset(self) -> tuple[float, float]:
        a = 1.0 / self.sensitivity_V_per_A
        return a, -a * self.zero_offset_V

    def zeroed(self, rest_counts: np.ndarray) -> "MotorCurrentSensor":
        """Return a copy whose zero offset is the mean output measured at rest."""
        rest_V = float(np.mean(self.adc.counts_to_volts(rest_counts)))
        return replace(self, zero_offset_V=rest_V)


@dataclass(frozen=True)
class StrainBridgeAmplifier(Sensor):
    """Half-bridge strain-gauge amplifier on the coupler (one gauge per face, bending).

    The channel is the amplifier's output voltage; the bridge constants are recorded so analysis can
    convert to microstrain (``labrig.analysis.strain``).

    excitation_V, gain, gauge_factor, gauge_resistance_ohm, lead_resistance_ohm, bridge
    (``"half-bending"`` on the rig), zero_offset_V (amplifier output at zero strain, V).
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

    def _volts_scale_offset(self) -> tuple[float, float]:
        return 1.0, 0.0

    def health_check(self, counts: np.ndarray) -> list[str]:
        problems = super().health_check(counts)
        if np.size(counts):
            level = float(np.median(self.to_physical(counts)))
            if abs(level) > self.max_imbalance_V:
                problems.append(
                    f"strain_bridge: amplifier output sits at {level:+.2f} V at start-up — the bridge is far out "
                    "of balance; re-balance (zero) the amplifier or check the gauge wiring"
                )
        return problems


SENSOR_CLASSES: dict[str, type[Sensor]] = {
    cls.__name__: cls for cls in (Accelerometer, Tachometer, MotorCurrentSensor, StrainBridgeAmplifier)
}


@dataclass(frozen=True)
class DigitalChannel:
    """The DAQ's digital input word, sampled with the analog channels (bit 0: crank index pulse)."""

    index_bit: int = 0

    channel: ClassVar[str] = "digital"

    def describe(self) -> dict[str, Any]:
        return {"name": "digital", "physical_name": "digital_bits", "units": "1", "scale": 1.0, "offset": 0.0,
                "sensor": "DigitalChannel", "calibration": {"index_bit": self.index_bit}}

    def rising_edges(self, words: np.ndarray, previous_word: int = 0) -> np.ndarray:
        """Indices (into ``words``) where the index bit goes from 0 to 1; ``previous_word`` is the sample before."""
        bit = (np.asarray(words, dtype=np.uint16) >> self.index_bit) & 1
        before = np.concatenate(([(previous_word >> self.index_bit) & 1], bit[:-1]))
        return np.flatnonzero((bit == 1) & (before == 0))


def default_sensors() -> dict[str, Sensor]:
    """The rig's default sensor set, keyed by channel name."""
    return {s.channel: s for s in (Accelerometer(), Tachometer(), MotorCurrentSensor(), StrainBridgeAmplifier())}


def sensors_from_identification(channels: list[dict], overrides: dict[str, dict] | None = None) -> dict[str, Sensor]:
    """Build sensors from an identify reply's channel list, then apply per-channel calibration overrides.

    Raises DeviceError for a channel whose sensor kind labrig does not know.
    """
    overrides = overrides or {}
    out: dict[str, Sensor] = {}
    for ch in channels:
        if ch.get("sensor") == "DigitalChannel":
            continue
        cls = SENSOR_CLASSES.get(ch.get("sensor", ""))
        if cls is None:
            raise DeviceError(
                f"device reports channel {ch.get('name')!r} with unknown sensor {ch.get('sensor')!r}; "
                f"labrig knows {sorted(SENSOR_CLASSES)}"
            )
        cal = {**ch.get("calibration", {}), **overrides.get(ch["name"], {})}
        out[ch["name"]] = cls.from_calibration(cal)
    unknown = set(overrides) - set(out)
    if unknown:
        raise ConfigError(f"rig config calibrates channel(s) {sorted(unknown)} that the device does not have: {sorted(out)}")
    return out


def warn_health(problems: list[str]) -> None:
    for p in problems:
        warnings.warn(p, HealthWarning, stacklevel=2)
