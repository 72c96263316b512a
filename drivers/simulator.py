"""Simulated rig DAQ: the mechanism model's physics played through the real wire protocol.

Three layers:

* :class:`SimConfig` (in :mod:`labrig.drivers.simconfig`, re-exported here with :class:`MotorDrive`) — what to simulate (the
  :class:`~labrig.rig.Conditions`, seed, pacing, faults, realism); parsed from
  ``sim://rig?speed=277&clearance=1.0&coupler=steel-5mm&seed=1&rate=max``.
* :class:`RigSignals` — deterministic signals as a pure function of the sample index: the same
  index range always yields the same counts (noise comes from a counter-based generator), so the
  ground truth of any recording can be recomputed exactly.
* :class:`SimulatedDaq` — the device: takes command bytes, answers them, and produces data frames
  paced at real time (or as fast as the reader takes), with optional fault injection.
"""
from __future__ import annotations

import math
import time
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
from labrig.drivers.simtruth import SimTruth, _kernels, _normal_table
from labrig.drivers.simconfig import (MAX_DEVICE_TIME_S, MODELS, URL_CONDITION_KEYS, MotorDrive,  # noqa: F401
                                      SimConfig)  # (re-exported)
from labrig.errors import DisconnectedError
from labrig.rig import SAMPLE_PERIOD_NS, SAMPLE_PERIOD_S


class RigSignals(SimTruth):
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
        """The rig model's revolution at the conditions (``model``: :data:`MODELS`)."""
        c = self.config.conditions
        return _played(self.config.model, c.speed_rpm, c.clearance_mm, c.coupler)

    @cached_property
    def ideal_cycle(self):
        """The same rig with an ideal joint: the smooth curve the impacts stand out of."""
        c = self.config.conditions
        return _played(self.config.model, c.speed_rpm, 0.0, c.coupler)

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

    def chain(self, accel: np.ndarray) -> np.ndarray:
        """One revolution of follower acceleration (m/s², on the model's crank-angle grid) as the sensor chain
        records it: the accelerometer's mounting resonance (second order, :attr:`MOUNT_Q`, at ``mount`` Hz when
        realism is on) and the chain's band limit (``bandwidth``, the raised cosine of
        :func:`~labrig.analysis.model.response.daq_view` with the model's phase, :meth:`SimConfig.chain_phase`),
        applied to the periodic revolution (played forward in time)."""
        _, _, period = self._angle_table
        cfg = self.config
        out = lowpass_periodic(accel, cfg.chain_bandwidth_hz() * period, cfg.chain_phase())
        fn = cfg.effect("mount")
        if fn > 0:
            f = np.fft.rfftfreq(accel.size, period / accel.size)
            r = f / fn
            out = np.fft.irfft(np.fft.rfft(out) / (1 - r**2 + 1j * r / self.MOUNT_Q), n=accel.size)
        return out

    @cached_property
    def _cycle_tables(self) -> dict[str, np.ndarray]:
        """Channel values over the crank-angle grid; the acceleration as the chain records it, split into the
        smooth ideal-joint curve and the impact part (the rest)."""
        c = self.cycle
        _, _, period = self._angle_table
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
        smooth = self.chain(self.ideal_cycle.follower_accel_m_s2)
        return {
            "accel": smooth,
            "impact": self.chain(c.follower_accel_m_s2) - smooth,
            "current": current,
            "strain": c.strain_top_microstrain,
            "strain_V": microstrain_to_volts(c.strain_top_microstrain, bridge_cfg) + b.zero_offset_V,
        }

    n_samples = None  # endless

    #: quality factor of the accelerometer's mounting resonance (a magnet or adhesive mount: 5-20)
    MOUNT_Q = 10.0
    #: mains frequency (Hz) and the amplitudes of its harmonics 1..7 relative to ``hum``
    MAINS_HZ = 50.0
    HUM_HARMONICS = (1.0, 0.3, 0.5, 0.1, 0.25, 0.05, 0.1)
    #: drift: periods (s) of the slow wander of the accelerometer's zero and their share of ``drift``
    DRIFT = ((47.0, 0.7), (293.0, 1.0))
    #: drive speed fluctuation: frequencies (Hz) of its components and their share of ``wobble``
    WOBBLE = ((0.13, 0.6), (1.7, 0.4))

    def prepare(self) -> None:
        """Build the model and load (on a cold cache: compile) the per-sample kernel before the sample clock
        starts, so that a device's reply to ``start`` is never held up by the first frames' compile."""
        self._cycle_tables  # noqa: B018
        self._realism  # noqa: B018
        self.counts(0, 1)

    @property
    def revolution_period_s(self) -> float:
        return self._angle_table[2]

    #: columns of :attr:`_time_table`, i.e. of :meth:`physical` (column 0 must stay the crank angle)
    COLUMNS = ("crank_angle_rad", "accel", "tach", "current", "strain_bridge", "strain_microstrain", "input_torque_Nm")

    @cached_property
    def _table_rows(self) -> int:
        """``m`` = 16 rows per sample period rounded up to a power of two (4096 … 2**21)."""
        return 1 << max(12, min(21, math.ceil(math.log2(16 * self.revolution_period_s / SAMPLE_PERIOD_S))))

    @cached_property
    def _table_angle(self) -> np.ndarray:
        theta, t_table, period = self._angle_table
        return np.interp(np.linspace(0.0, period, self._table_rows + 1), t_table, theta)

    @cached_property
    def _time_table(self) -> np.ndarray:
        """Every signal over one revolution on a uniform grid of time within it, (7, m + 1) float64.

        Rows :attr:`COLUMNS`: crank angle in the revolution (rad), follower acceleration (m/s², the smooth
        ideal-joint part; the impact part is :attr:`_impact_row`), crank speed (rpm), motor current (A), bridge
        amplifier output (V), coupler strain (µε), input torque (N·m). ``m`` = 16 rows per sample period rounded
        up to a power of two (4096 … 2**21), so looking a sample up adds well under 1 % of a 1.6 kHz component
        to the crank-angle grid's own interpolation (that grid has ~4 points per sample at 277 rpm).
        """
        theta, _, _ = self._angle_table
        angle = self._table_angle
        grid = self.cycle.crank_angle_rad
        tables = self._cycle_tables
        out = np.empty((len(self.COLUMNS), angle.size))  # row-major per signal: the lookup reads two neighbours
        out[0] = angle
        out[2] = np.interp(angle, theta, self._speed_table_rpm)
        for row, values in ((1, tables["accel"]), (3, tables["current"]), (4, tables["strain_V"]),
                            (5, tables["strain"]), (6, self.cycle.input_torque_Nm)):
            out[row] = np.interp(angle, grid, values, period=2 * np.pi)
        return out

    @cached_property
    def _impact_row(self) -> np.ndarray:
        """The impact part of the recorded acceleration over one revolution on the time grid (m/s²)."""
        return np.interp(self._table_angle, self.cycle.crank_angle_rad, self._cycle_tables["impact"], period=2 * np.pi)

    @cached_property
    def _realism(self) -> dict[str, Any]:
        """Kernel arguments of the realism effects (all zero / empty with realism off)."""
        cfg, kernel = self.config, _kernels()
        period = self.revolution_period_s
        rng = np.random.default_rng([cfg.seed, 0x5EA1])  # phases: a pure function of the seed
        wobble = cfg.effect("wobble")
        warp = np.array([[wobble * share / (2 * np.pi * f), 2 * np.pi * f, rng.uniform(0, 2 * np.pi)]
                         for f, share in self.WOBBLE] if wobble else np.zeros((0, 3))).reshape(-1, 3)
        hum, drift = cfg.effect("hum"), cfg.effect("drift")
        tones = [(hum * a, 2 * np.pi * self.MAINS_HZ * (h + 1), rng.uniform(0, 2 * np.pi))
                 for h, a in enumerate(self.HUM_HARMONICS) if hum]
        tones += [(drift * share, 2 * np.pi / T, rng.uniform(0, 2 * np.pi)) for T, share in self.DRIFT if drift]
        impact = self._impact_row
        # the revolutions of the size / angle spread start where the impact part is quietest (no burst is cut)
        win = max(self._table_rows // 72, 1)  # 5° of crank angle
        quiet = np.convolve(np.abs(np.concatenate((impact[-win:], impact[:-1], impact[:win]))),
                            np.ones(2 * win + 1), mode="valid")
        omega = self.config.conditions.crank_rad_s
        return {
            "cut": float(np.argmin(quiet)) * period / self._table_rows,
            "spread": cfg.effect("spread"),
            "jitter_s": np.radians(cfg.effect("jitter")) / omega,
            "rev_key": np.uint64(kernel.splitmix64(np.uint64((cfg.seed ^ 0xA5A5A5A5A5A5) % 2**64))),
            "warp": np.ascontiguousarray(warp, dtype=np.float64),
            "tones": np.ascontiguousarray(np.array(tones, dtype=np.float64).reshape(-1, 3)),
            "adc_lsb": cfg.effect("adc_noise"),
            "pulse_fault": cfg.effect("pulse_faults"),
        }

    @cached_property
    def _speed_table_rpm(self) -> np.ndarray:
        theta, t_table, _ = self._angle_table
        return np.gradient(theta, t_table) * 60 / (2 * np.pi)

    def table_time_of(self, t: np.ndarray) -> np.ndarray:
        """Table time (s) at device time ``t`` (s): the drive's speed fluctuation shifts the motion in time."""
        t = np.asarray(t, dtype=np.float64)
        warp = self._realism["warp"]
        return t + sum(a * np.sin(w * t + ph) for a, w, ph in warp)

    def time_of_table_time(self, tau: np.ndarray) -> np.ndarray:
        """Device time (s) at which table time ``tau`` (s) is reached (inverse of :meth:`table_time_of`)."""
        tau = np.asarray(tau, dtype=np.float64)
        t = tau.copy()
        for _ in range(30):  # a contraction: |d warp / dt| = wobble << 1
            t = tau - (self.table_time_of(t) - t)
        return t

    def time_of_angle(self, angle: np.ndarray) -> np.ndarray:
        """Time (s) at which the unwrapped crank angle (rad; 0 at sample 0) is reached."""
        return self.time_of_table_time(self._table_time_of_angle(angle))

    def _table_time_of_angle(self, angle: np.ndarray) -> np.ndarray:
        theta, t_table, period = self._angle_table
        angle = np.asarray(angle, dtype=np.float64)
        rev = np.floor(angle / (2 * np.pi))
        return rev * period + np.interp(angle - 2 * np.pi * rev, theta, t_table)

    @property
    def _pulse_angle_rad(self) -> float:
        return self.INDEX_PULSE_S * self.config.conditions.crank_rad_s

    def _impact_args(self) -> tuple:
        r = self._realism
        return (self._impact_row, r["cut"], r["spread"], r["jitter_s"], r["rev_key"], _normal_table(), r["warp"])

    def physical(self, first: int, n: int) -> dict[str, np.ndarray]:
        """Noise-free physical values of samples ``first .. first+n-1`` (keys :attr:`COLUMNS` and ``index``).

        ``crank_angle_rad`` is unwrapped (0 at sample 0); ``index`` is the crank index pulse (bool, as the
        crank passes it: the pulse faults of the realism are the sensor's). The acceleration includes the
        revolution's impact spread and the chain's response, not hum, drift or noise.
        """
        kernel = _kernels()
        out = np.empty((max(n, 0), len(self.COLUMNS)))
        kernel.lookup(int(first), out.shape[0], SAMPLE_PERIOD_S, self.revolution_period_s, self._time_table,
                      self.COLUMNS.index("accel"), *self._impact_args(), self.COLUMNS.index("tach"), out)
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
        function of the seed and the sample index), through the sensor's calibration and the ADC; with
        realism on, plus the effects of docs/drivers.md "Realism" (all pure functions of seed and index).
        """
        out = np.empty((max(n, 0), len(self.sensors) + 1), dtype=np.uint16)
        r = self._realism
        tach_col = [s.channel for s in self.sensors].index("tach")
        _kernels().counts(int(first), out.shape[0], SAMPLE_PERIOD_S, self.revolution_period_s, *self._quantiser,
                          self._pulse_angle_rad, 1 << self.digital.index_bit, self._impact_row, r["cut"], r["spread"],
                          r["jitter_s"], r["rev_key"], r["warp"], tach_col, r["tones"], r["adc_lsb"],
                          r["pulse_fault"], out)
        return out

    def encoded_frames(self, first: int, n: int, stream_id: int, first_counter: int, samples_per_frame: int) -> bytes:
        """Samples ``first .. first+n-1`` (:meth:`counts`) as the DATA frames
        ``protocol.encode_data_frames(stream_id, first_counter, self.counts(first, n), samples_per_frame)``."""
        return protocol.encode_data_frames(stream_id, first_counter, self.counts(first, n), samples_per_frame)

    def accel_noise_rms(self) -> float:
        """White noise on the recorded acceleration (m/s² rms): sensor noise and ADC noise."""
        lsb = 1.0 / abs(self.accelerometer.counts_affine()[0])
        sensor = self.NOISE["accel"] if self.config.noise else 0.0
        return float(np.hypot(sensor, self.config.effect("adc_noise") * lsb))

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


def _model(name: str):
    from labrig.analysis.model import response

    return getattr(response, MODELS[name][0])


def _played(name: str, speed_rpm: float, clearance_mm: float, coupler: str):
    """The model's revolution on the angle the device plays, increasing with time (docs/model.md §D11)."""
    from labrig.analysis.model.response import in_rotation_sense

    return in_rotation_sense(_model(name)(speed_rpm, clearance_mm, coupler))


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
