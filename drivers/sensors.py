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

The code lives by what it holds: :mod:`labrig.drivers.sensor_base` (the ADC, the :class:`Sensor` base with its
calibration and field checks, the health-check thresholds) and :mod:`labrig.drivers.sensor_types` (the four
sensor families and the index-pulse bit); this module builds a device's sensors from its identify reply and
re-exports every public name.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from labrig.drivers.sensor_base import (ACCEL_BIAS_WARN_FRACTION, CURRENT_NEGATIVE_WARN_A, DEAD_MIN_SAMPLES,
                                        DERIVED_KEYS, G0, SATURATION_REFUSE_FRACTION, SATURATION_WARN_FRACTION,
                                        TACH_REVERSED_WARN_RPM, Adc, HealthWarning, Sensor, warn_health)
from labrig.drivers.sensor_types import (BRIDGE_TYPES, SENSOR_CLASSES, Accelerometer, DigitalChannel,
                                         MotorCurrentSensor, StrainBridgeAmplifier, Tachometer, default_sensors)
from labrig.errors import ConfigError, DeviceError
from labrig.rig import PULLEY_RATIO

__all__ = ["ACCEL_BIAS_WARN_FRACTION", "BRIDGE_TYPES", "CURRENT_NEGATIVE_WARN_A", "DEAD_MIN_SAMPLES", "DERIVED_KEYS",
           "G0", "PULLEY_RATIO", "SATURATION_REFUSE_FRACTION", "SATURATION_WARN_FRACTION", "SENSOR_CLASSES",
           "TACH_REVERSED_WARN_RPM", "Accelerometer", "Adc", "DigitalChannel", "HealthWarning", "MotorCurrentSensor",
           "Sensor", "StrainBridgeAmplifier", "Tachometer", "default_sensors", "sensors_from_identification",
           "warn_health"]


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
