"""Simulated rig DAQ: the mechanism model's physics played through the real wire protocol.

Three layers:

* :class:`SimConfig` — what to simulate (the :class:`~labrig.rig.Conditions`, seed, pacing, faults); parsed from
  ``sim://rig?speed=277&clearance=1.0&coupler=steel-5mm&seed=1&rate=max``.
* :class:`RigSignals` — deterministic signals as a pure function of the sample index: the same
  index range always yields the same counts (noise comes from a counter-based generator), so the
  ground truth of any recording can be recomputed exactly.
* :class:`SimulatedDaq` — the device: takes command bytes, answers them, and produces data frames
  paced at real time (or as fast as the reader takes), with optional fault injection.
"""
from __future__ import annotations

import functools
import math
import time
import urllib.parse
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any

import numpy as np
from scipy.integrate import cumulative_trapezoid

from labrig.drivers import protocol
from labrig.drivers.sensors import (
    Accelerometer,
    DigitalChannel,
    MotorCurrentSensor,
    StrainBridgeAmplifier,
    Tachometer,
)
from labrig.analysis.model.response import lowpass_periodic
from labrig.errors import DisconnectedError, UsageError
from labrig.rig import (DAQ_BANDWIDTH_HZ, NOMINAL_CONDITIONS, FLYWHEEL_KG_M2, Conditions, check_number, clip, shown,
                        MOTOR_NO_LOAD_CURRENT_A,
                        MOTOR_ROTOR_INERTIA_KG_M2, MOTOR_TORQUE_CONSTANT_NM_A, PULLEY_RATIO, SAMPLE_PERIOD_NS,
                        SAMPLE_PERIOD_S)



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


class RigSignals:
    """Deterministic sensor signals of the simulated rig as a function of sample index.

    The crank angle follows from the flywheel's energy balance over one revolution of the model's
    input torque (speed fluctuation), the other channels from the model's steady-state cycle
    (:func:`labrig.analysis.model.response.steady_state_cycle`) looked up at the crank angle.
    """

    #: sensor noise (rms, physical units) — accelerometer, crank rpm, A, V at the amplifier output
    NOISE = {"accel": 3.0, "tach": 0.4, "current": 0.05, "strain_bridge": 0.004}
    INDEX_PULSE_S = 0.001

    def __init__(self, config: SimConfig, drive: MotorDrive | None = None) -> None:
        self.config = config
        self.drive = drive or MotorDrive(pulley_ratio=Tachometer().pulley_ratio)
        self.accelerometer = Accelerometer()
        self.tachometer = Tachometer(pulley_ratio=self.drive.pulley_ratio)
        self.current_sensor = MotorCurrentSensor()
        self.bridge = StrainBridgeAmplifier(zero_offset_V=0.021)
        self.digital = DigitalChannel()
        self.sensors = (self.accelerometer, self.tachometer, self.current_sensor, self.bridge)

    # --- model ----------------------------------------------------------------------------
    @cached_property
    def cycle(self):
        from labrig.analysis.model.response import device_cycle

        # the pre-identification model the impact detector is tuned to (see device_cycle)
        c = self.config.conditions
        return device_cycle(c.speed_rpm, c.clearance_mm, c.coupler)

    @cached_property
    def _angle_table(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(θ grid over [0, 2π], time within the revolution at θ, period of one revolution)."""
        c = self.cycle
        theta = np.append(c.crank_angle_rad, 2 * np.pi)
        torque = np.append(c.input_torque_Nm, c.input_torque_Nm[0])
        d = self.drive
        inertia = d.flywheel_kg_m2 + d.motor_inertia_kg_m2 * d.pulley_ratio**2
        omega0 = self.config.conditions.crank_rad_s
        # ½Jω² = ½Jω0² + ∫(T_mean − T_load)dθ : the flywheel absorbs the load torque's fluctuation
        work = cumulative_trapezoid(torque.mean() - torque, theta, initial=0.0)
        work -= work.mean()
        omega = np.sqrt(np.maximum(omega0**2 + 2 * work / inertia, (0.2 * omega0) ** 2))
        t = cumulative_trapezoid(1.0 / omega, theta, initial=0.0)
        return theta, t, float(t[-1])

    @cached_property
    def _cycle_tables(self) -> dict[str, np.ndarray]:
        """Channel values over the crank-angle grid, anti-alias filtered like the DAQ's input stage."""
        c = self.cycle
        _, _, period = self._angle_table
        cutoff_harmonic = DAQ_BANDWIDTH_HZ * period  # the DAQ's anti-alias filter, in harmonics of the crank frequency
        # the flywheel and the motor's electrical time constant keep impact spikes out of the current:
        # the supply sees the torque demand low-passed to the drive's bandwidth
        bandwidth_harmonic = self.drive.current_bandwidth_Hz * period
        current = self.drive.no_load_current_A + lowpass_periodic(c.input_torque_Nm, bandwidth_harmonic) / (
            self.drive.pulley_ratio * self.drive.torque_constant_Nm_per_A
        )
        from labrig.analysis.signals.strain import BridgeConfig, microstrain_to_volts

        b = self.bridge
        bridge_cfg = BridgeConfig(bridge=b.bridge, excitation_V=b.excitation_V, gain=b.gain,
                                  gauge_factor=b.gauge_factor, gauge_resistance_ohm=b.gauge_resistance_ohm,
                                  lead_resistance_ohm=b.lead_resistance_ohm)
        return {
            "accel": lowpass_periodic(c.follower_accel_m_s2, cutoff_harmonic),
            "current": current,
            "strain": c.strain_top_microstrain,
            "strain_V": microstrain_to_volts(c.strain_top_microstrain, bridge_cfg) + b.zero_offset_V,
        }

    n_samples = None  # endless

    def prepare(self) -> None:
        """Build the model (seconds, cached) before the sample clock starts."""
        self._cycle_tables  # noqa: B018

    @property
    def revolution_period_s(self) -> float:
        return self._angle_table[2]

    #: columns of :attr:`_time_table`, i.e. of :meth:`physical` (column 0 must stay the crank angle)
    COLUMNS = ("crank_angle_rad", "accel", "tach", "current", "strain_bridge", "strain_microstrain", "input_torque_Nm")

    @cached_property
    def _time_table(self) -> np.ndarray:
        """Every signal over one revolution on a uniform grid of time within it, (7, m + 1) float64.

        Rows :attr:`COLUMNS`: crank angle in the revolution (rad), follower acceleration (m/s²),
        crank speed (rpm), motor current (A), bridge amplifier output (V), coupler strain (µε), input
        torque (N·m). ``m`` = 16 rows per sample period rounded up to a power of two (4096 … 2**21),
        so looking a sample up adds well under 1 % of a 1.6 kHz component to the crank-angle grid's
        own interpolation (that grid has ~4 points per sample at 277 rpm).
        """
        theta, t_table, period = self._angle_table
        m = 1 << max(12, min(21, math.ceil(math.log2(16 * period / SAMPLE_PERIOD_S))))
        angle = np.interp(np.linspace(0.0, period, m + 1), t_table, theta)
        grid = self.cycle.crank_angle_rad
        tables = self._cycle_tables
        out = np.empty((len(self.COLUMNS), m + 1))  # row-major per signal: the lookup reads two neighbours
        out[0] = angle
        out[2] = np.interp(angle, theta, self._speed_table_rpm)
        for row, values in ((1, tables["accel"]), (3, tables["current"]), (4, tables["strain_V"]),
                            (5, tables["strain"]), (6, self.cycle.input_torque_Nm)):
            out[row] = np.interp(angle, grid, values, period=2 * np.pi)
        return out

    @cached_property
    def _speed_table_rpm(self) -> np.ndarray:
        theta, t_table, _ = self._angle_table
        return np.gradient(theta, t_table) * 60 / (2 * np.pi)

    def time_of_angle(self, angle: np.ndarray) -> np.ndarray:
        """Time (s) at which the unwrapped crank angle (rad; 0 at sample 0) is reached."""
        theta, t_table, period = self._angle_table
        angle = np.asarray(angle, dtype=np.float64)
        rev = np.floor(angle / (2 * np.pi))
        return rev * period + np.interp(angle - 2 * np.pi * rev, theta, t_table)

    @property
    def _pulse_angle_rad(self) -> float:
        return self.INDEX_PULSE_S * self.config.conditions.crank_rad_s

    def physical(self, first: int, n: int) -> dict[str, np.ndarray]:
        """Noise-free physical values of samples ``first .. first+n-1`` (keys :attr:`COLUMNS` and ``index``).

        ``crank_angle_rad`` is unwrapped (0 at sample 0); ``index`` is the crank index pulse (bool).
        """
        kernel = _kernels()
        out = np.empty((max(n, 0), len(self.COLUMNS)))
        kernel.lookup(int(first), out.shape[0], SAMPLE_PERIOD_S, self.revolution_period_s, self._time_table, out)
        values = dict(zip(self.COLUMNS, out.T))
        values["index"] = np.mod(values["crank_angle_rad"], 2 * np.pi) < self._pulse_angle_rad
        return values

    @cached_property
    def _quantiser(self) -> tuple:
        """Kernel arguments for :meth:`counts` that depend on the sensors and the seed only."""
        kernel = _kernels()
        gains, offsets = zip(*(s.counts_affine() for s in self.sensors))
        noise = [self.NOISE[s.channel] if self.config.noise else 0.0 for s in self.sensors]
        key = np.uint64(kernel.splitmix64(np.uint64(self.config.seed % 2**64)))  # np.uint64: a Python int dispatches slowly
        rows = [self.COLUMNS.index(s.channel) for s in self.sensors]
        return (self._time_table[0], np.ascontiguousarray(self._time_table[rows]), np.array(gains),
                np.array(offsets), np.array([float(s.adc.max_count) for s in self.sensors]), np.array(noise),
                _normal_table(), key)

    def counts(self, first: int, n: int) -> np.ndarray:
        """Raw counts (n, 5) of samples ``first .. first+n-1``: accel, tach, current, strain_bridge, digital.

        Each analog channel is its physical value plus Gaussian sensor noise (:attr:`NOISE` rms; a pure
        function of the seed and the sample index), through the sensor's calibration and the ADC.
        """
        out = np.empty((max(n, 0), len(self.sensors) + 1), dtype=np.uint16)
        _kernels().counts(int(first), out.shape[0], SAMPLE_PERIOD_S, self.revolution_period_s, *self._quantiser,
                          self._pulse_angle_rad, 1 << self.digital.index_bit, out)
        return out

    def encoded_frames(self, first: int, n: int, stream_id: int, first_counter: int, samples_per_frame: int) -> bytes:
        """Samples ``first .. first+n-1`` (:meth:`counts`) as the DATA frames
        ``protocol.encode_data_frames(stream_id, first_counter, self.counts(first, n), samples_per_frame)``."""
        return protocol.encode_data_frames(stream_id, first_counter, self.counts(first, n), samples_per_frame)

    def truth(self, n_samples: int, per_sample_limit: int | None = None,
              sample_truth: dict[str, np.ndarray] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Ground truth of samples 0..n_samples-1: impacts, crank angle, speed, strain.

        Impact truth covers all samples; the per-sample arrays the first ``per_sample_limit`` samples.
        ``sample_truth``: the per-sample arrays from :meth:`sample_truth`, computed beforehand for at
        least that many samples (e.g. while recording); they are cut to length.
        """
        period = self.revolution_period_s
        n_rev = int(np.ceil(n_samples * SAMPLE_PERIOD_S / period)) + 1
        phases = np.sort(np.mod(np.asarray(self.cycle.impact_angles_rad, dtype=np.float64), 2 * np.pi))
        rev = np.repeat(np.arange(n_rev), phases.size)
        angles = 2 * np.pi * rev + np.tile(phases, n_rev)
        t = self.time_of_angle(angles)
        keep = t < n_samples * SAMPLE_PERIOD_S
        peaks = np.tile(np.asarray(self.cycle.impact_peak_force_N, dtype=np.float64), n_rev)
        n_per_sample = n_samples if per_sample_limit is None else min(n_samples, per_sample_limit)
        arrays = {
            "impact_t_s": t[keep],
            "impact_sample": np.rint(t[keep] / SAMPLE_PERIOD_S).astype(np.int64),
            "impact_revolution": rev[keep].astype(np.int64),
            "impact_crank_angle_deg": np.degrees(np.mod(angles[keep], 2 * np.pi)),
            "impact_peak_contact_force_N": peaks[keep],
        }
        if sample_truth is None or min(len(v) for v in sample_truth.values()) < n_per_sample:
            sample_truth = self.sample_truth(n_per_sample)
        arrays.update({name: v[:n_per_sample] for name, v in sample_truth.items()})
        attrs = {
            "source": "labrig simulated device",
            "sim_url": self.config.to_url(),
            "revolution_period_s": period,
            "impact_angles_per_revolution_deg": np.degrees(phases).tolist(),
            "units": {"impact_t_s": "s", "crank_angle_deg": "deg", "crank_speed_rpm": "rpm", "accel_m_s2": "m/s^2",
                      "strain_microstrain": "microstrain", "input_torque_Nm": "N*m",
                      "impact_peak_contact_force_N": "N", "impact_crank_angle_deg": "deg"},
            "model": self.cycle.params,
            "per_sample_truth_samples": n_per_sample,
        }
        return arrays, attrs

    def sample_truth(self, n: int) -> dict[str, np.ndarray]:
        """Noise-free per-sample truth of samples 0..n-1, float32: ``crank_angle_deg`` (unwrapped),
        ``crank_speed_rpm``, ``accel_m_s2``, ``strain_microstrain``, ``input_torque_Nm``."""
        arrays = {name: np.empty(max(n, 0), dtype=np.float32) for name in
                  ("crank_angle_deg", "crank_speed_rpm", "accel_m_s2", "strain_microstrain", "input_torque_Nm")}
        step = 1 << 18  # bounded float64 temporaries, whatever the length
        for a in range(0, n, step):
            b = min(a + step, n)
            phys = self.physical(a, b - a)
            arrays["crank_angle_deg"][a:b] = np.degrees(phys["crank_angle_rad"])
            arrays["crank_speed_rpm"][a:b] = phys["tach"]
            arrays["accel_m_s2"][a:b] = phys["accel"]
            arrays["strain_microstrain"][a:b] = phys["strain_microstrain"]
            arrays["input_torque_Nm"][a:b] = phys["input_torque_Nm"]
        return arrays

    def identification(self) -> dict[str, Any]:
        channels = [s.describe() for s in self.sensors] + [self.digital.describe()]
        for ch in channels:
            ch.pop("scale", None)
            ch.pop("offset", None)
        return {
            "device": "labrig simulated rig DAQ",
            "kind": "daq",
            "serial": self.config.serial,
            "firmware": "sim-1.0",
            "protocol": protocol.PROTOCOL_VERSION,
            "sample_period_ns": SAMPLE_PERIOD_NS,
            "channels": channels,
            "simulation": {"url": self.config.to_url(), **self.config.query()},
        }


def _kernels():
    """The compiled simulator loops (numba, compiled on first use and cached on disk)."""
    from labrig.drivers import _simkernel

    return _simkernel


@functools.cache
def _normal_table() -> np.ndarray:
    return _kernels().normal_quantile_table()


class SimulatedDaq:
    """The simulated device: command bytes in, reply and data bytes out.

    ``source`` supplies the samples: anything with ``counts(first, n) -> (n, n_channels) uint16``,
    ``identification() -> dict``, ``prepare()`` and ``n_samples`` (None for an endless source); the
    default is the physics of :class:`RigSignals`. Pacing, framing and fault injection come from
    ``config``. ``clock`` is injectable (a function returning seconds) so tests can drive time.
    """

    def __init__(self, config: SimConfig, clock=time.monotonic, source=None) -> None:
        self.config = config
        self.signals = source if source is not None else RigSignals(config)
        self.clock = clock
        self._decoder = protocol.StreamDecoder()
        self._out = bytearray()
        self._running = False
        self._t0 = 0.0
        self._next_sample = 0  # next sample to send (device counter, starts at 0 on start)
        self._counter_base = 0
        self._period_ns = SAMPLE_PERIOD_NS
        self._rng = np.random.default_rng(config.seed + 7919)
        self.disconnected = False
        self.sent_samples = 0

    # --- commands -------------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        for msg in self._decoder.feed(bytes(data)).messages:
            if msg.kind == protocol.COMMAND:
                self._out += protocol.encode_message(protocol.REPLY, self.config.stream, msg.seq, self._answer(msg.body))

    def _answer(self, body: dict) -> dict:
        cmd = body.get("cmd")
        if cmd == "identify":
            self.signals.prepare()  # build the model now, not when the sample clock starts
            return {"ok": True, **self.signals.identification()}
        if cmd == "start":
            self._running = True
            self.signals.prepare()  # built at identify; a device started blind builds it here
            self._next_sample = 0
            self._t0 = self.clock()
            return {"ok": True, "first_sample": self._counter_base}
        if cmd == "stop":
            self._running = False
            return {"ok": True, "last_sample": self._counter_base + self._next_sample - 1}
        if cmd == "set_period":
            period = body.get("period_ns")
            if period != SAMPLE_PERIOD_NS:
                return {"ok": False, "error": f"this DAQ samples at {SAMPLE_PERIOD_NS} ns only, not {period}"}
            return {"ok": True, "period_ns": self._period_ns}
        return {"ok": False, "error": f"unknown command {cmd!r}"}

    # --- data -----------------------------------------------------------------------------
    def due_samples(self) -> int:
        """Samples the device has acquired so far (real time) — or a big batch at rate=max."""
        if not self._running:
            return self._next_sample
        if self.config.rate == "max":
            return self._next_sample + 64 * self.config.frame
        return int((self.clock() - self._t0) / SAMPLE_PERIOD_S)

    def produce(self) -> bytes:
        """Bytes the device has sent since the last call (replies first, then whole data frames)."""
        if self.disconnected:
            raise DisconnectedError("simulated device disconnected")
        cfg = self.config
        out = bytes(self._out)
        self._out.clear()
        if not self._running:
            return out
        due = self.due_samples()
        if cfg.disconnect_after is not None and due * SAMPLE_PERIOD_S >= cfg.disconnect_after:
            self.disconnected = True
            due = int(cfg.disconnect_after / SAMPLE_PERIOD_S)
        end = getattr(self.signals, "n_samples", None)
        if end is not None and due >= end:
            due = end  # a finite source (a replayed session) sends its last, possibly short, frame
            n = due - self._next_sample
        else:
            n = (due - self._next_sample) // cfg.frame * cfg.frame
        if n <= 0:
            return out
        first = self._next_sample
        self._next_sample += n
        data = self._inject_faults(self._frames(first, n))
        return out + data if out else data

    def _frames(self, first: int, n: int) -> bytes:
        cfg = self.config
        stalling = cfg.stall_after is not None and cfg.stall > 0
        if not stalling and hasattr(self.signals, "encoded_frames"):  # the usual case, in one compiled call
            self.sent_samples += n
            return self.signals.encoded_frames(first, n, cfg.stream, self._counter_base + first, cfg.frame)
        counts = self.signals.counts(first, n)
        keep = None
        if stalling:
            idx = np.arange(first, first + n) * SAMPLE_PERIOD_S
            keep = ~((idx >= cfg.stall_after) & (idx < cfg.stall_after + cfg.stall))
        if keep is None or keep.all():
            self.sent_samples += n
            return protocol.encode_data_frames(cfg.stream, self._counter_base + first, counts, cfg.frame)
        # during a stall the samples are acquired but never sent: they reach the reader as a gap
        pieces = []
        edges = np.flatnonzero(np.diff(np.concatenate(([0], keep.view(np.int8), [0]))))
        for a, b in zip(edges[::2], edges[1::2]):
            a = int(np.ceil(a / cfg.frame) * cfg.frame)
            if b > a:
                self.sent_samples += b - a
                pieces.append(protocol.encode_data_frames(cfg.stream, self._counter_base + first + a, counts[a:b], cfg.frame))
        return b"".join(pieces)

    def _inject_faults(self, data: bytes) -> bytes:
        cfg = self.config
        if not (cfg.corrupt or cfg.drop) or not data:
            return data
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        if cfg.corrupt:
            hit = np.flatnonzero(self._rng.random(buf.size) < cfg.corrupt)
            buf[hit] ^= (1 << self._rng.integers(0, 8, hit.size)).astype(np.uint8)
        if cfg.drop:
            buf = buf[self._rng.random(buf.size) >= cfg.drop]
        return buf.tobytes()

    @property
    def running(self) -> bool:
        return self._running
