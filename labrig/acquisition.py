"""Acquisition engine: serial streams → one sample clock → a crash-safe session.

A reader thread per stream decodes frames and hands blocks over a bounded queue to the writer
(the calling thread), so reading is never blocked by disk I/O. A full queue is an *overrun*: the
blocks are dropped, and recorded and reported as a gap — never silently. Stopping by duration, by
sample count, by Ctrl-C or by SIGTERM each leaves a complete, closed session.

The reader threads and the aligner are :mod:`labrig.stream_readers`; what an acquisition reports,
:mod:`labrig.acquisition_result`.

Library use::

    from labrig.acquisition import acquire
    result = acquire(simulate=True, speed_rpm=415, clearance_mm=0.5, duration_s=2.0)
    print(result.path, result.n_samples, result.gaps)
"""
from __future__ import annotations

import queue
import signal
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

import labrig
from labrig.acquisition_result import AcquisitionResult, ArrivalRate, Progress
from labrig.config import DEFAULT_DURATION_S, SAMPLE_PERIOD_NS, SAMPLE_PERIOD_S, RigConfig, load_config
from labrig.drivers.daq import GAP_WINDOW_SAMPLES, DaqDevice, open_port
from labrig.drivers.sensors import PULLEY_RATIO, DigitalChannel, Sensor, sensors_from_identification, warn_health
from labrig.errors import ConfigError, DeviceError, DiskFullError, LabrigError, UsageError
from labrig.rig import Conditions, check_number
from labrig.session import ChannelSpec, SessionWriter
from labrig.stream_readers import _Aligner, _StreamReader

if TYPE_CHECKING:
    from labrig.drivers.simulator import SimConfig

QUEUE_BLOCKS = 1024
PROGRESS_INTERVAL_S = 0.25
FLUSH_INTERVAL_S = 0.9  # journal fsync + HDF5 flush: the power-loss window and the live-reader lag (a SIGKILL loses nothing written)
HEALTH_CHECK_SAMPLES = 1024
#: no valid samples from a stream for this long ends the acquisition (``watchdog_s``; ``--watchdog``), s
WATCHDOG_S = 5.0
#: the signals that stop an acquisition cleanly (SIGINT arrives as KeyboardInterrupt)
STOP_SIGNALS = ("SIGTERM", "SIGHUP", "SIGQUIT")
MAX_WATCHDOG_S = 86400.0  #: a day
#: longest recording one call may ask for: 30 days (10.6 G samples, ~110 GB for the 5 standard channels)
MAX_DURATION_S = 30 * 86400.0
MAX_SAMPLES = int(MAX_DURATION_S / SAMPLE_PERIOD_S)
#: per-sample truth arrays for the first minute (246k samples, ~5 MB; the simulator regenerates any other
#: range exactly from /truth's sim_url); impact truth always covers the whole session
MAX_TRUTH_SAMPLES = 60 * 4098


def default_session_path(output_dir: str | Path, conditions: Conditions) -> Path:
    """``<output_dir>/<UTC time>_<conditions>.h5`` (e.g. ``..._415rpm_0.5mm_aluminium-4mm.h5``)."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%fZ")
    return Path(output_dir) / f"{stamp}_{conditions.label()}.h5"


def samples_of_duration(duration_s: Any, where: str = "--duration") -> int:
    """Samples in ``duration_s`` seconds of the rig's clock; UsageError (exit 2) unless
    0 < duration <= :data:`MAX_DURATION_S` and finite.

    >>> samples_of_duration(1.0)
    4098
    """
    check_number(duration_s, "duration", 0.0, MAX_DURATION_S, lo_open=True, unit="s", where=where)
    return max(1, int(round(duration_s / SAMPLE_PERIOD_S)))


class Acquisition:
    """Record one session from one or more DAQ streams.

    Parameters
    ----------
    devices : DaqDevice or list of them (opened; identified here)
    output : path of the session file (parent folders are created)
    n_samples : stop after this many samples (None: until :meth:`stop`, Ctrl-C or SIGTERM)
    config : rig configuration (conditions, mechanism, calibration overrides, operator)
    progress : optional callback receiving :class:`Progress`
    handle_signals : stop cleanly on SIGTERM, SIGHUP and SIGQUIT (only from the main thread)
    watchdog_s : a stream that delivers no valid sample for this long (s) ends the acquisition with a
        DeviceError naming its port, the session closed ``interrupted`` with everything received;
        None: wait for ever
    monitor : optional live view (:class:`labrig.live.LiveSource`): ``monitor.begin(specs, sample_period_s)``
        once the channels are known, then ``monitor.block(first_index, raw, valid)`` for every block written
        (it must return at once: it only queues)
    sim_config : the :class:`~labrig.drivers.simulator.SimConfig` of the one simulated device, if the caller
        made it (its ground truth is then computed from it, not from the URL in the device's reply)

    The session records ``config.conditions`` for a simulated device, and for a real one only the
    conditions the configuration states (:attr:`RigConfig.stated`); the others are stored as unknown
    (JSON ``null``, no flat attribute) with a warning.
    """

    def __init__(self, devices: DaqDevice | Sequence[DaqDevice], output: str | Path, *,
                 n_samples: int | None = None, config: RigConfig | None = None,
                 progress: Callable[[Progress], None] | None = None, handle_signals: bool = True,
                 queue_blocks: int = QUEUE_BLOCKS, watchdog_s: float | None = WATCHDOG_S,
                 sim_config: "SimConfig | None" = None, monitor: Any = None) -> None:
        self.devices = [devices] if isinstance(devices, DaqDevice) else list(devices)
        if not self.devices:
            raise UsageError("an acquisition needs at least one stream")
        if n_samples is not None and n_samples <= 0:
            raise UsageError(f"number of samples must be positive, got {n_samples}")
        self.watchdog_s = None if watchdog_s is None else \
            check_number(watchdog_s, "watchdog", 0.0, MAX_WATCHDOG_S, lo_open=True, unit="s")
        self.output = Path(output)
        self.n_target = n_samples
        self.config = config or RigConfig()
        self.sim_config = sim_config
        self.recorded_conditions = self.config.conditions
        self.progress = progress
        self.handle_signals = handle_signals
        self.monitor = monitor
        self.queue: queue.Queue = queue.Queue(maxsize=queue_blocks)
        self._stop = threading.Event()
        self._stop_reason = ""
        self.warnings: list[str] = []
        self.gaps: list[tuple[int, int]] = []
        self.digital: DigitalChannel | None = None

    def stop(self, reason: str = "stopped") -> None:
        """Ask the acquisition to finish (thread-safe, signal-safe)."""
        if not self._stop.is_set():
            self._stop_reason = reason
        self._stop.set()
        for dev in self.devices:
            dev.interrupt()

    # --- setup ----------------------------------------------------------------------------
    def _channels(self) -> tuple[list[ChannelSpec], list[int], list[dict[str, Sensor]]]:
        specs: list[ChannelSpec] = []
        widths, sensors = [], []
        self._sensor_columns: list[tuple[int, str, Sensor]] = []  # (session column, channel name, sensor)
        for dev in self.devices:
            ident = dev.identify()
            calibrated = sensors_from_identification(ident["channels"], self.config.calibration,
                                                     check_unknown_overrides=False)
            dev.sensors = calibrated
            sensors.append(calibrated)
            for ch in ident["channels"]:
                name = ch["name"]
                if name in calibrated:
                    desc = calibrated[name].describe()
                elif ch.get("sensor") == "DigitalChannel":
                    digital = DigitalChannel(**{k: v for k, v in ch.get("calibration", {}).items() if k == "index_bit"})
                    self.digital = self.digital or digital
                    desc = digital.describe()
                else:
                    raise DeviceError(f"{dev.url}: channel {name!r} has no sensor labrig knows")
                if any(s.name == name for s in specs):
                    # a second DAQ with the same channel layout: its channels get a stream prefix (s2_accel, ...)
                    prefix = f"s{len(widths) + 1}_"
                    desc = {**desc, "name": prefix + name, "physical_name": prefix + desc["physical_name"]}
                    if any(s.name == desc["name"] for s in specs):
                        raise ConfigError(f"stream {len(widths) + 1} repeats channel {name!r}; give the devices distinct channel names")
                if name in calibrated:
                    self._sensor_columns.append((len(specs), desc["name"], calibrated[name]))
                specs.append(ChannelSpec(**desc, raw_dtype="uint16"))
            widths.append(len(ident["channels"]))
            if ident.get("sample_period_ns", SAMPLE_PERIOD_NS) != SAMPLE_PERIOD_NS:
                raise DeviceError(f"{dev.url}: device samples every {ident.get('sample_period_ns')} ns, the rig clock is {SAMPLE_PERIOD_NS} ns")
        unknown = set(self.config.calibration) - {s.name for s in specs}
        if unknown:
            raise ConfigError(f"{self.config.source}: [calibration] names channel(s) {sorted(unknown)} that no device has; "
                              f"the devices have {[s.name for s in specs]}")
        return specs, widths, sensors

    def _metadata(self, sensors: list[dict[str, Sensor]]) -> dict[str, Any]:
        from labrig.analysis.model.mechanism import default_mechanism

        cfg = self.config
        cond = self.recorded_conditions
        mech = default_mechanism(cfg.coupler, **cfg.mechanism)
        coupler = mech.coupler
        rig = {
            "L1_m": mech.L1, "L2_m": mech.L2, "L3_m": mech.L3, "L4_m": mech.L4,
            "m2_kg": mech.m2, "m3_kg": mech.m3, "m4_kg": mech.m4,
            "I2_kg_m2": mech.I2, "I3_kg_m2": mech.I3, "I4_kg_m2": mech.I4,
            "coupler": cond.coupler,
            "coupler_material": getattr(coupler, "material", ""),
            "coupler_thickness_mm": 1000 * getattr(coupler, "thickness_m", float("nan")),
            "clearance_mm": cond.clearance_mm, "nominal_speed_rpm": cond.speed_rpm,
            "pulley_ratio": next((x.pulley_ratio for group in sensors for x in group.values()
                                  if hasattr(x, "pulley_ratio")), PULLEY_RATIO),
            "flywheel_kg_m2": 0.026,
            "mechanism_overrides": cfg.mechanism,
        }
        if cond.coupler is None:  # the masses and inertias above are those of the nominal coupler
            rig["coupler_assumed_for_masses"] = cfg.coupler
        return rig

    # --- run ------------------------------------------------------------------------------
    def run(self) -> AcquisitionResult:
        """Record until the target, a stop or a fault; the session is closed whatever happens.

        SIGTERM, SIGHUP and SIGQUIT stop it cleanly from the start to the closed file (status
        ``interrupted``). Raises the fault that ended it (a LabrigError saying the session was closed,
        or any other exception as it was) after closing the session with everything received.
        """
        old_handlers = self._install_signals()
        try:
            return self._record()
        finally:
            self._restore_signals(old_handlers)

    def _record(self) -> AcquisitionResult:
        specs, widths, sensors = self._channels()
        self._truth_thread = self._prepare_truth()
        idents = {f"stream{i}": dev.identification for i, dev in enumerate(self.devices)}
        simulated = all("simulation" in (dev.identification or {}) for dev in self.devices)
        cfg = self.config
        self.recorded_conditions = self._conditions_to_record(simulated)
        if not self.recorded_conditions.known:
            missing = [k for k, v in self.recorded_conditions.as_dict().items() if v is None]
            self.warnings.append(f"no {', '.join(missing)} given for {', '.join(d.url for d in self.devices)}: "
                                 "recorded as unknown (the analysis uses the measured crank speed); "
                                 "give --speed/--clearance/--coupler or correct it later with `labrig annotate`")
        self.output.parent.mkdir(parents=True, exist_ok=True)
        writer = SessionWriter(
            self.output, specs, sample_period_ns=SAMPLE_PERIOD_NS, rig=self._metadata(sensors),
            conditions=self.recorded_conditions,
            operator=cfg.operator, notes=cfg.notes, transport_urls=[d.url for d in self.devices],
            simulated=simulated, devices=idents, flush_interval_s=FLUSH_INTERVAL_S,
        )
        if self.monitor is not None:
            self.monitor.begin(specs, SAMPLE_PERIOD_S)
        digital_col = next((i for i, s in enumerate(specs) if s.name == "digital"), None)
        tach_col = next((i for i, s in enumerate(specs) if s.name == "tach"), None)
        aligner = _Aligner(widths)
        readers: list[_StreamReader] = []
        status, reason, error = "complete", "", None
        previous_word = 0
        corrupt = 0
        lost = 0
        t_start = t_last_block = time.monotonic()
        arrivals = ArrivalRate()  # the device's rate as received, from its first sample's arrival
        last_progress = 0.0
        crank_rpm = float("nan")
        health_done = False
        health_samples: list[np.ndarray] = []
        try:
            for i, dev in enumerate(self.devices):
                if self.watchdog_s is not None:  # no outage longer than the watchdog passes: no longer gap either
                    dev.gap_window_samples = min(GAP_WINDOW_SAMPLES, int((self.watchdog_s + 1.0) / SAMPLE_PERIOD_S))
                first_counter = dev.start()
                readers.append(_StreamReader(i, dev, None if dev.passive else first_counter, self.queue, self._stop,
                                             width=widths[i], watchdog_s=self.watchdog_s, started_at=time.monotonic()))
            t_start = t_last_block = time.monotonic()
            arrivals = ArrivalRate(started_s=t_start)
            for r in readers:
                r.start()
            alive = len(readers)
            while alive:
                try:
                    stream, first, samples = self.queue.get(timeout=0.1)
                except queue.Empty:
                    stream = None
                if stream is not None:
                    if first is None:
                        alive -= 1
                        aligner.done[stream] = True
                        if readers[stream].error is not None and error is None:
                            error = readers[stream].error
                            if readers[stream].error_status == "failed":
                                status, reason = "failed", _reason(error)
                            self.stop(f"stream {stream} failed: {error}")
                    else:
                        aligner.push(stream, first, samples)
                ready = aligner.pop(final=False)
                if ready is not None:
                    first_index = aligner.written - len(ready[0])
                    raw, valid = ready
                    if self.n_target is not None:
                        room = max(0, self.n_target - first_index)
                        raw, valid = raw[:room], valid[:room]
                    if not health_done:  # on the first HEALTH_CHECK_SAMPLES valid samples, before they are written
                        health_samples.append(raw[valid])
                        if sum(len(h) for h in health_samples) >= HEALTH_CHECK_SAMPLES:
                            health_done = True
                            self._health(np.concatenate(health_samples)[:HEALTH_CHECK_SAMPLES])
                    lost += self._write(writer, first_index, raw, valid, readers)
                    t_last_block = time.monotonic()
                    received = aligner.written  # before trimming to the requested count
                    arrivals.add(t_last_block, received)
                    if digital_col is not None and len(raw):
                        edges = self.digital.rising_edges(raw[:, digital_col], previous_word)
                        if edges.size:
                            writer.add_events("crank_index", first_index + edges)
                        previous_word = int(raw[-1, digital_col])
                    if tach_col is not None and len(raw):
                        crank_rpm = float(specs[tach_col].scale * raw[-256:, tach_col].mean() + specs[tach_col].offset)
                    if self.n_target is not None and writer.n_samples >= self.n_target:
                        self.stop("requested number of samples reached")
                now = time.monotonic()
                if self.progress and now - last_progress >= PROGRESS_INTERVAL_S:
                    last_progress = now
                    corrupt = sum(r.corrupt_frames for r in readers)
                    self.progress(Progress(writer.n_samples, self.n_target, now - t_start, crank_rpm,
                                           arrivals.rate_hz(),
                                           len(self.gaps), lost, corrupt))
            # flush what the streams delivered before they stopped
            ready = aligner.pop(final=True)
            if ready is not None and (self.n_target is None or writer.n_samples < self.n_target):
                raw, valid = ready
                first_index = aligner.written - len(raw)
                if self.n_target is not None:
                    room = max(0, self.n_target - first_index)
                    raw, valid = raw[:room], valid[:room]
                lost += self._write(writer, first_index, raw, valid, readers)
        except KeyboardInterrupt:
            status, reason = "interrupted", f"stopped by Ctrl-C (SIGINT) after {writer.n_samples} samples"
            self._stop.set()
        except BaseException as exc:  # noqa: BLE001 - whatever it is, the session closes as failed with its data
            status, reason, error = "failed", _reason(exc), exc
            self._stop.set()
        finally:
            self._stop.set()
            for dev in self.devices:
                dev.interrupt()
            for r in readers:  # first the readers end, so that no reader decodes beside the stop command
                r.join(timeout=2.0)
            for dev in self.devices:
                try:
                    dev.stop()
                except Exception:  # noqa: BLE001 - the session is closed below whatever the device does
                    pass
        if status == "complete":
            if error is not None:
                status, reason = "interrupted", f"{error}"
            elif self._stop_reason.startswith("SIG"):
                status, reason = "interrupted", f"stopped by {self._stop_reason} after {writer.n_samples} samples"
            elif self.n_target is not None and writer.n_samples < self.n_target:
                status, reason = "interrupted", f"streams ended after {writer.n_samples} of {self.n_target} samples"
        for r in readers:
            self.warnings.extend(r.warnings)
        # the corrupt frames whose loss lies inside the session (a reader reads on beyond its end)
        corrupt = sum(c for r in readers for start, c in r.corrupt_at if start < writer.n_samples) + \
            sum(r.trailing_corrupt for r in readers)
        # blocks dropped after the last recorded sample are not part of the session
        overrun = sum(max(0, min(c, writer.n_samples - f)) for r in readers for f, c in r.overrun)
        if getattr(self, "_truth_signals", None) is not None and writer.n_samples and not isinstance(error, DiskFullError):
            try:
                self._truth(writer)
            except Exception as exc:  # noqa: BLE001 - the recording is closed in any case; the truth is extra
                self.warnings.append(f"ground truth not stored: {_reason(exc)}")
        gaps = list(self.gaps)
        try:
            writer.close(status, reason)
        except LabrigError:
            if error is None:
                raise
        achieved = arrivals.rate_hz()
        result = AcquisitionResult(
            path=self.output, n_samples=writer.n_samples, duration_s=writer.n_samples * SAMPLE_PERIOD_S,
            status=status, reason=reason, gaps=gaps, corrupt_frames=corrupt, overrun_samples=overrun,
            achieved_rate_hz=achieved, warnings=self.warnings, first_sample_delay_s=arrivals.first_delay_s,
        )
        if isinstance(error, LabrigError):
            raise type(error)(f"{error} — the session {self.output} {writer.outcome()}") from None
        if error is not None:
            raise error
        return result

    def _write(self, writer: SessionWriter, first_index: int, raw: np.ndarray, valid: np.ndarray,
               readers: list[_StreamReader]) -> int:
        """Append a block, turning invalid runs into gaps with a reason; returns samples lost."""
        if not len(raw):
            return 0
        if self.monitor is not None:
            self.monitor.block(first_index, raw, valid)
        if valid.all():
            writer.append(first_index, raw)
            return 0
        edges = np.flatnonzero(np.diff(np.concatenate(([1], valid.view(np.int8), [1]))))
        lost = 0
        start = 0
        for a, b in zip(edges[::2], edges[1::2]):
            if a > start:
                writer.append(first_index + start, raw[start:a])
            reason = self._gap_reason(first_index + a, first_index + b, readers)
            writer.add_gap(first_index + a, int(b - a), reason)
            if self.gaps and self.gaps[-1][0] + self.gaps[-1][1] == first_index + a:
                self.gaps[-1] = (self.gaps[-1][0], self.gaps[-1][1] + int(b - a))
            else:
                self.gaps.append((int(first_index + a), int(b - a)))
            lost += int(b - a)
            start = b
        if start < len(raw):
            writer.append(first_index + start, raw[start:])
        return lost

    @staticmethod
    def _gap_reason(a: int, b: int, readers: list[_StreamReader]) -> str:
        """Why session samples [a, b) are missing."""
        for r in readers:
            for first, count, reason in r.discontinuities:
                if first < b and a < first + count:
                    return reason
        if any(a <= o < b for r in readers for o, _ in r.overrun):
            return "reader queue overrun (writer too slow)"
        return "samples lost on the link (corrupt or missing frames)"

    def _health(self, raw: np.ndarray) -> None:
        """Start-up health checks on the first valid samples (warn, or DeviceError to refuse)."""
        for column, name, sensor in self._sensor_columns:
            problems = sensor.health_check(raw[:, column], name=name)
            self.warnings.extend(problems)
            warn_health(problems)

    def _device_sim_config(self) -> "SimConfig | None":
        """The SimConfig of the one simulated device (the caller's, else parsed once from its reply), or None."""
        if len(self.devices) != 1 or "simulation" not in (self.devices[0].identification or {}):
            return None
        if self.sim_config is None:  # a simulator in another process (simulate-device on a pty): its reply says
            from labrig.drivers.simulator import SimConfig

            self.sim_config = SimConfig.from_url(self.devices[0].identification["simulation"]["url"])
        return self.sim_config

    def _conditions_to_record(self, simulated: bool) -> Conditions:
        """The stated conditions; unstated ones from the simulated device that plays them, else unknown."""
        cfg = self.config
        sim = self._device_sim_config()
        if sim is None:
            return cfg.conditions if simulated else cfg.recorded_conditions
        stated = {k: v for k, v in cfg.conditions.as_dict().items() if k in cfg.stated}
        played = sim.conditions.as_dict()
        differ = [f"{k} {v} (the device plays {played[k]})" for k, v in stated.items() if v != played[k]]
        if differ:
            self.warnings.append(f"stated conditions differ from the simulated device's: {', '.join(differ)}; "
                                 "the stated ones are recorded")
        return Conditions(**{**played, **stated})

    def _prepare_truth(self) -> threading.Thread | None:
        """Build the simulator's model for the ground truth in the background while recording
        (the device may run in another process), so closing the session stays quick."""
        sim = self._device_sim_config()  # the caller's (in-process sim://): the reply's URL is not parsed again
        if sim is None:
            return None
        from labrig.drivers.simulator import RigSignals

        signals = self._truth_signals = RigSignals(sim)
        self._sample_truth = None
        n_per_sample = MAX_TRUTH_SAMPLES if self.n_target is None else min(self.n_target, MAX_TRUTH_SAMPLES)

        def build() -> None:
            signals.prepare()
            self._sample_truth = signals.sample_truth(n_per_sample)

        thread = threading.Thread(target=build, name="labrig-truth-model", daemon=True)
        thread.start()
        return thread

    def _truth(self, writer: SessionWriter) -> None:
        if self._truth_thread is not None:
            self._truth_thread.join()
        arrays, attrs = self._truth_signals.truth(writer.n_samples, per_sample_limit=MAX_TRUTH_SAMPLES,
                                                  sample_truth=self._sample_truth)
        writer.write_truth(arrays, attrs)

    def _install_signals(self) -> dict[int, Any]:
        """Stop cleanly on SIGTERM, SIGHUP (terminal closed) and SIGQUIT; returns the handlers they replace."""
        if not self.handle_signals or threading.current_thread() is not threading.main_thread():
            return {}
        old = {}
        for name in STOP_SIGNALS:
            signum = getattr(signal, name, None)
            if signum is not None:
                old[signum] = signal.signal(signum, lambda signo, frame, name=name: self.stop(name))
        return old

    @staticmethod
    def _restore_signals(old: dict[int, Any]) -> None:
        for signum, handler in old.items():
            signal.signal(signum, handler)


def _reason(exc: BaseException) -> str:
    """A session's status reason for an exception: its message, or the kind of a bug."""
    return str(exc) if isinstance(exc, LabrigError) else f"internal error: {type(exc).__name__}: {exc}"


def acquire(port: str | Sequence[str] | None = None, *, simulate: bool = False, speed_rpm: float | None = None,
            clearance_mm: float | None = None, coupler: str | None = None, duration_s: float | None = None,
            n_samples: int | None = None, output: str | Path | None = None, config: RigConfig | str | Path | None = None,
            operator: str | None = None, notes: str | None = None, seed: int = 1, rate: str = "real",
            sim_options: dict[str, Any] | None = None, progress: Callable[[Progress], None] | None = None,
            handle_signals: bool = True, watchdog_s: float | None = WATCHDOG_S, monitor: Any = None) -> AcquisitionResult:
    """Record a session: the one-call library API behind ``labrig acquire``.

    Parameters
    ----------
    port : serial port(s) or URL(s); None with ``simulate=True`` uses a simulated rig
    simulate : use the built-in simulated DAQ (``sim://rig?...``) for the given conditions
    speed_rpm, clearance_mm, coupler : rig conditions, numbers or typed text (default: the config's; a
        simulated rig plays the nominal ones for those not given, a real port records them as unknown);
        the config passed in is not modified
    duration_s / n_samples : when to stop (default 1.0 s = 4098 samples); give at most one
    output : session file (default: ``sessions/<UTC time>_<conditions>.h5``)
    config : RigConfig or a TOML path
    seed, rate, sim_options : simulator noise seed, pacing (``"real"``/``"max"``) and extra sim:// options
    monitor : live view fed with every block (see :class:`Acquisition`)
    watchdog_s : no valid sample from a stream for this long (s) ends the recording with a DeviceError
        naming the port, the session closed ``interrupted`` (None: no watchdog)

    Ports come from ``port``, else from the config's ``[[streams]]``; only with neither (or with
    ``simulate=True``) is the simulator recorded. A port that cannot be opened is a DeviceError
    before any session file is made.
    """
    cfg = config if isinstance(config, RigConfig) else load_config(config)
    cfg = cfg.with_conditions(where="options", speed_rpm=speed_rpm, clearance_mm=clearance_mm, coupler=coupler)
    cfg = cfg.with_(operator=cfg.operator if operator is None else operator, notes=cfg.notes if notes is None else notes)
    if duration_s is not None and n_samples is not None:
        raise UsageError("give either a duration or a number of samples, not both")
    if duration_s is not None:
        n_samples = samples_of_duration(duration_s)
    elif n_samples is None:
        n_samples = samples_of_duration(DEFAULT_DURATION_S)
    else:
        n_samples = check_number(n_samples, "number of samples", 1, MAX_SAMPLES, integer=True,
                                 where="--samples")
    if port is None and not simulate:
        port = cfg.streams or None
        simulate = port is None
    sim = None
    if simulate:
        from labrig.drivers.simulator import SimConfig

        sim = SimConfig(conditions=cfg.conditions, seed=seed, rate=rate, **(sim_options or {}))
        urls = [sim.to_url()]
    else:
        urls = [port] if isinstance(port, str) else list(port)
    path = Path(output) if output is not None else default_session_path(
        cfg.output_dir, cfg.conditions if simulate else cfg.recorded_conditions)
    devices: list[DaqDevice] = []
    try:
        for url in urls:
            devices.append(DaqDevice(open_port(url), url=url))
        return Acquisition(devices, path, n_samples=n_samples, config=cfg, progress=progress,
                           handle_signals=handle_signals, watchdog_s=watchdog_s, sim_config=sim,
                           monitor=monitor).run()
    finally:
        for dev in devices:
            dev.close()


__all__ = ["Acquisition", "AcquisitionResult", "Progress", "acquire", "default_session_path", "labrig"]
