"""Configuration of a simulated rig: :class:`SimConfig`, parsed from and written as a ``sim://rig?...`` URL, and
the drive it simulates (:class:`MotorDrive`).

Split from :mod:`labrig.drivers.simulator` (which re-exports every name here): the options, their defaults and
their validation (docs/drivers.md, "The simulated DAQ" and "Realism").
"""
from __future__ import annotations

import urllib.parse
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from labrig.errors import UsageError
from labrig.rig import (DAQ_BANDWIDTH_HZ, DAQ_CHAIN_PHASE, FLYWHEEL_KG_M2, IDENTIFIED_RIG, MOTOR_NO_LOAD_CURRENT_A,
                        MOTOR_ROTOR_INERTIA_KG_M2, MOTOR_TORQUE_CONSTANT_NM_A, NOMINAL_CONDITIONS, PULLEY_RATIO,
                        Conditions, check_number, clip, shown)


#: sim:// query keys of the conditions (the transport's short names) -> :class:`Conditions` fields
URL_CONDITION_KEYS: dict[str, str] = {"speed": "speed_rpm", "clearance": "clearance_mm", "coupler": "coupler"}


@dataclass(frozen=True)
class SimConfig:
    """Parameters of a simulated rig (the query string of a ``sim://`` URL).

    conditions : the test conditions (:class:`labrig.rig.Conditions`: speed, clearance, coupler; the URL
    writes them as ``speed``, ``clearance``, ``coupler``); seed : noise seed; rate : ``"real"`` (pace at
    4098 Hz) or ``"max"``; noise : add sensor noise; corrupt : probability per byte of a bit flip; drop :
    probability per byte of losing it; stall_after / stall : stop sending for ``stall`` s after
    ``stall_after`` s of device time (the samples of the stall are lost); disconnect_after : close the
    port after this many seconds of device time; frame : samples per data frame; serial : device serial
    number; stream : the stream id in the frames.

    What a real rig adds (docs/drivers.md, "Realism"; each on by default, 0 switches one off, ``realism=0``
    all of them): mount : accelerometer mounting resonance (Hz; quality factor 10); hum : 50 Hz mains hum on the accelerometer (m/s² amplitude of the fundamental; harmonics 2-7
    falling off); drift : slow zero drift of the accelerometer (m/s² amplitude); spread : impact size spread
    from revolution to revolution (σ of the log of the size factor); jitter : impact angle spread (° rms);
    wobble : crank speed fluctuation from the drive (fraction of the speed, peak); pulse_faults : probability
    per revolution of a missed index pulse, and of a doubled one; adc_noise : ADC noise (counts rms, every
    analog channel; off with ``noise=0`` too).

    model : the rig model played (:data:`MODELS`): ``pre-identification`` (default: the model the impact
    detector and its tests are tuned to, labrig.analysis.model.response.device_cycle) or ``identified``
    (labrig.rig.IDENTIFIED_RIG, response.identified_cycle); bandwidth : the measurement chain's bandwidth (Hz;
    default the model's own: 0.4 fs = 1639 Hz, or the identified 900 Hz), applied with realism off too, with the
    model's own phase (zero for the pre-identification model, causal — minimum phase — for the identified one:
    :meth:`chain_phase`).

    The conditions are validated by :class:`Conditions` alone; the other options here (UsageError, exit 2).
    """

    conditions: Conditions = NOMINAL_CONDITIONS
    seed: int = 1
    rate: str = "real"
    noise: bool = True
    corrupt: float = 0.0
    drop: float = 0.0
    stall_after: float | None = None
    stall: float = 0.0
    disconnect_after: float | None = None
    frame: int = 32
    serial: str = "SIM-0001"
    stream: int = 0
    realism: bool = True
    mount: float = 2500.0
    bandwidth: float | None = None
    model: str = "pre-identification"
    hum: float = 1.0
    drift: float = 2.0
    spread: float = 0.15
    jitter: float = 0.5
    wobble: float = 0.01
    pulse_faults: float = 0.002
    adc_noise: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.conditions, Conditions) or not self.conditions.known:
            raise UsageError(f"a simulated rig needs known conditions (labrig.rig.Conditions), got {self.conditions!r}")
        if self.rate not in ("real", "max"):
            raise UsageError(f"rate must be 'real' or 'max', got {shown(self.rate)}")
        check_number(self.seed, "seed", 0, 2**63 - 1, integer=True)
        for name in ("corrupt", "drop"):
            check_number(getattr(self, name), name, 0.0, 1.0, hi_open=True, unit="probability per byte")
        for name in ("stall_after", "disconnect_after"):
            if getattr(self, name) is not None:
                check_number(getattr(self, name), name, 0.0, MAX_DEVICE_TIME_S, unit="s of device time")
        check_number(self.stall, "stall", 0.0, MAX_DEVICE_TIME_S, unit="s")
        check_number(self.frame, "frame (samples per data frame)", 1, 4096, integer=True)
        check_number(self.stream, "stream", 0, 255, integer=True)
        if not isinstance(self.realism, bool):
            raise UsageError(f"realism must be 1 or 0, got {shown(self.realism)}")
        check_number(self.mount, "mount (accelerometer mounting resonance)", 0.0, 1e6, unit="Hz, 0 = none")
        if self.model not in MODELS:
            raise UsageError(f"model must be one of {', '.join(MODELS)}, got {shown(self.model)}")
        if self.bandwidth is not None:
            check_number(self.bandwidth, "bandwidth (measurement chain)", 50.0, 1e6, unit="Hz")
        for name, hi, unit in (("hum", 1e4, "m/s² amplitude"), ("drift", 1e4, "m/s² amplitude"),
                               ("spread", 2.0, "sigma of the log size factor"), ("jitter", 30.0, "deg rms"),
                               ("wobble", 0.2, "fraction of the speed"), ("adc_noise", 100.0, "counts rms")):
            check_number(getattr(self, name), name, 0.0, hi, unit=unit)
        check_number(self.pulse_faults, "pulse_faults", 0.0, 0.5, unit="probability per revolution")

    def chain_bandwidth_hz(self) -> float:
        """The measurement chain's bandwidth (Hz): ``bandwidth``, else the model's own (:data:`MODELS`)."""
        return float(self.bandwidth) if self.bandwidth is not None else MODELS[self.model][1]

    def chain_phase(self) -> str:
        """The measurement chain's phase (``"zero"`` or ``"minimum"``: causal), the model's own (:data:`MODELS`)."""
        return MODELS[self.model][2]

    def thesis_angle_deg(self, device_angle_deg: float | np.ndarray) -> float | np.ndarray:
        """A crank angle the device's record gives (deg, counted in the crank's sense of rotation from the index
        pulse) on the thesis' counter-clockwise angle theta: the same for a counter-clockwise model, 360° - psi
        for a clockwise one (docs/model.md §D11).

        >>> SimConfig(model="identified").thesis_angle_deg(10.0), SimConfig().thesis_angle_deg(10.0)
        (350.0, 10.0)
        """
        a = np.asarray(device_angle_deg, dtype=float)
        theta = np.mod(360.0 - a, 360.0) if MODELS[self.model][3] == -1 else np.mod(a, 360.0)
        return float(theta) if theta.ndim == 0 else theta

    def effect(self, name: str) -> float:
        """A realism option's value as the simulator applies it (0 when ``realism`` is off or, for
        ``adc_noise``, ``noise`` is off)."""
        if not self.realism or (name == "adc_noise" and not self.noise):
            return 0.0
        return float(getattr(self, name))

    @classmethod
    def from_url(cls, url: str) -> "SimConfig":
        """Parse ``sim://rig?speed=277&clearance=1.0&...``; UsageError (exit 2) names a bad option."""
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "sim":
            raise UsageError(f"not a simulator URL (expected sim://rig?...): {clip(url)!r}")
        types = {f.name: f.type for f in fields(cls) if f.name != "conditions"}
        known = [*URL_CONDITION_KEYS, *types]
        values: dict[str, Any] = {}
        texts: dict[str, str] = {}
        try:
            query = urllib.parse.parse_qs(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query))
        except ValueError:
            raise UsageError(f"{clip(url)!r}: the options must be key=value pairs joined by &; known: {', '.join(known)}") from None
        for key, vals in query.items():
            if key in URL_CONDITION_KEYS:
                texts[URL_CONDITION_KEYS[key]] = vals[-1]
            elif key in types:
                values[key] = _parse_value(key, vals[-1], str(types[key]))
            else:
                raise UsageError(f"unknown simulator option {shown(key)} in {clip(url)!r}; known: {', '.join(known)}")
        return cls(conditions=Conditions.from_text(where=clip(url), **texts), **values)

    def query(self) -> dict[str, Any]:
        """The options as the URL names them: ``speed``, ``clearance``, ``coupler`` and the device options."""
        conditions = {key: getattr(self.conditions, name) for key, name in URL_CONDITION_KEYS.items()}
        return {**conditions, **{f.name: getattr(self, f.name) for f in fields(self) if f.name != "conditions"}}

    def to_url(self) -> str:
        """The ``sim://`` URL of this configuration (the conditions always, other options when not default)."""
        default = SimConfig().query()
        query = {k: v for k, v in self.query().items() if v != default[k] or k in (*URL_CONDITION_KEYS, "seed")}
        return "sim://rig?" + urllib.parse.urlencode({k: _format_value(v) for k, v in query.items()})

    def physics_key(self) -> Conditions:
        """What the physics depends on: the conditions."""
        return self.conditions


@dataclass(frozen=True)
class MotorDrive:
    """DC motor, pulley and flywheel that drive the crank (thesis §3.5: MAGMOTOR C/S 40 Z2 500).

    torque_constant_Nm_per_A : Kt of the motor; 24 V at 2700 rpm gives Ke ≈ 0.085 V·s/rad = Kt.
    no_load_current_A        : current drawn by friction and windage with the mechanism idle.
    flywheel_kg_m2           : flywheel on the crank shaft (0.026 kg·m²).
    motor_inertia_kg_m2      : rotor inertia, reflected to the crank by ratio².
    pulley_ratio             : motor rpm / crank rpm.
    current_bandwidth_Hz     : how fast the motor current follows the crank's torque demand (flywheel
                               plus armature L/R); impact spikes above it do not reach the supply.
    """

    torque_constant_Nm_per_A: float = MOTOR_TORQUE_CONSTANT_NM_A
    no_load_current_A: float = MOTOR_NO_LOAD_CURRENT_A
    flywheel_kg_m2: float = FLYWHEEL_KG_M2
    motor_inertia_kg_m2: float = MOTOR_ROTOR_INERTIA_KG_M2
    pulley_ratio: float = PULLEY_RATIO
    current_bandwidth_Hz: float = 60.0


#: the rig models a simulated device can play: name -> (response function name, chain bandwidth Hz, chain phase
#: as the model's impacts are seen through it: labrig.analysis.model.response.CHAIN_PHASES, crank direction in
#: the thesis' counter-clockwise angle: +1, or -1 for a clockwise rig, which the device plays on psi = 360° - theta)
MODELS: dict[str, tuple[str, float, str, int]] = {
    "pre-identification": ("device_cycle", DAQ_BANDWIDTH_HZ, "zero", 1),
    "identified": ("identified_cycle", IDENTIFIED_RIG["bandwidth_hz"], DAQ_CHAIN_PHASE, int(IDENTIFIED_RIG["direction"])),
}

#: longest stall / disconnect time a simulator URL may ask for (s of device time: a year)
MAX_DEVICE_TIME_S: float = 365 * 86400.0


def _parse_value(key: str, text: str, type_name: str) -> Any:
    try:
        if "bool" in type_name:
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if "float" in type_name:
            if "None" not in type_name and text.lower() == "none":
                return 0.0  # an effect switched off
            return None if text.lower() in ("", "none") and "None" in type_name else float(text)
        if "int" in type_name:
            return int(text)
        return text
    except ValueError:
        raise UsageError(f"simulator option {key}={shown(text)} is not a valid {type_name}") from None


def _format_value(v: Any) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    return "none" if v is None else str(v)
