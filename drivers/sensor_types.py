"""The rig's sensor families: accelerometer, tachometer (and its index-pulse bit), motor current sensor,
strain bridge amplifier, each a :class:`labrig.drivers.sensor_base.Sensor` with its parameters, conversion and
health check; :data:`SENSOR_CLASSES` names them as the device's identify reply does."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from labrig.errors import ConfigError, DeviceError
from labrig.drivers.sensor_base import ACCEL_BIAS_WARN_FRACTION, CURRENT_NEGATIVE_WARN_A, G0, \
    TACH_REVERSED_WARN_RPM, Sensor
from labrig.rig import PULLEY_RATIO

#: bridge types the strain analysis knows (``labrig.analysis.signals.strain.BRIDGES``)
BRIDGE_TYPES = ("quarter", "half-axial", "half-bending", "full-bending")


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
