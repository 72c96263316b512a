"""Replay a recorded session through the real device, wire protocol and acquisition chain.

A recorded session (:class:`labrig.session.SessionReader`) becomes a *source* for the existing
simulated device (:class:`labrig.drivers.simulator.SimulatedDaq`): the device asks the source for
raw counts by sample index and frames them exactly as the simulator does (pacing ``rate=real|max``,
framing and fault injection come from :class:`~labrig.drivers.simulator.SimConfig`).  So a replay
can be

* opened like any serial port: ``replay:///abs/path/session.h5?rate=max&loop=0`` (pyserial URL
  handler :mod:`labrig.protocol_replay`, registered when this module is imported),
* served on a pseudo-terminal (:func:`serve_replay_pty`), or
* re-acquired into a new session (:func:`replay_to`, ``labrig replay FILE --to OUT.h5``).

Gaps of the recorded session are never sent: the device's sample counter jumps over them, so the
receiver sees them as lost samples and the copy has the same gaps.  A gap at the very end of a
session cannot cross the wire (a receiver only notices missing samples when a later frame
arrives), so a re-acquired copy ends at the last recorded sample.

Library use::

    import labrig.replay                      # registers replay://
    from labrig.drivers.daq import DaqDevice, open_port
    dev = DaqDevice(open_port("replay:///data/run42.h5?rate=max"), url="replay:///data/run42.h5")
    labrig.replay.replay_to("run42.h5", "run42-copy.h5", rate="max")
"""
from __future__ import annotations

import time
import urllib.parse
from dataclasses import fields
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import serial
import typer

from labrig.drivers import protocol
from labrig.drivers.sensors import sensors_from_identification
from labrig.drivers.simulator import SimConfig, SimulatedDaq
from labrig.rig import NOMINAL_CONDITIONS
from labrig.errors import ConfigError, DeviceError, SessionError, SessionFormatError, UsageError
from labrig.session import SessionReader

if "labrig" not in serial.protocol_handler_packages:  # replay:// -> labrig.protocol_replay
    serial.protocol_handler_packages.append("labrig")

__all__ = [
    "CACHE_SAMPLES",
    "ReplaySource",
    "ReplayDaq",
    "replay_url",
    "parse_replay_url",
    "open_replay_device",
    "serve_replay_pty",
    "replay_to",
    "replay_command",
]

#: samples read from the session file at a time (per refill of the read-ahead cache): bounds memory
#: to ``CACHE_SAMPLES * n_channels * 2`` bytes (640 KiB for 5 channels) whatever the session length
CACHE_SAMPLES = 1 << 16
#: SimConfig fields that describe physics, not the device: meaningless for a replay
_NOT_REPLAY_OPTIONS = ("conditions", "noise", "serial")
_REPLAY_OPTIONS = tuple(f.name for f in fields(SimConfig) if f.name not in _NOT_REPLAY_OPTIONS) + ("loop",)


class ReplaySource:
    """Raw counts of a recorded session by sample index: a source for :class:`SimulatedDaq`.

    Parameters
    ----------
    session : path of a session file, or an open :class:`SessionReader` (then the caller keeps
        ownership; :meth:`close` does not close it)
    loop : repeat the session endlessly (sample ``i`` of the device is sample ``i mod N`` of the
        session); :attr:`n_samples` is then None (endless)
    cache_samples : samples read from the file per refill (memory bound)

    Raises
    ------
    SessionFormatError
        Not a readable session, no samples, a channel that is not uint16, or a channel whose sensor
        cannot be rebuilt from its stored calibration (one line naming file and channel).
    """

    def __init__(self, session: str | Path | SessionReader, *, loop: bool = False,
                 cache_samples: int = CACHE_SAMPLES) -> None:
        self._owns = not isinstance(session, SessionReader)
        self.session = SessionReader(session) if self._owns else session
        try:
            self._check()
        except BaseException:
            self.close()
            raise
        s = self.session
        self.path = s.path
        self.loop = bool(loop)
        self.recorded_samples = s.n_samples
        self.names = list(s.channels)
        self.n_channels = len(self.names)
        self.cache_samples = max(1, int(cache_samples))
        gaps = s.gaps
        order = np.argsort(gaps[:, 0], kind="stable") if len(gaps) else np.zeros(0, dtype=np.int64)
        self._gap_starts = gaps[order, 0].astype(np.int64)
        self._gap_ends = np.minimum(gaps[order, 0] + gaps[order, 1], self.recorded_samples).astype(np.int64)
        self._cache_first = 0
        self._cache = np.zeros((0, self.n_channels), dtype=np.uint16)
        self._ident = self._identification()

    def _check(self) -> None:
        s = self.session
        where = str(s.path)
        if s.n_samples <= 0:
            raise SessionFormatError(f"{where}: the session has no samples to replay")
        for name, spec in s.channels.items():
            if np.dtype(spec.raw_dtype) != np.uint16:
                raise SessionFormatError(
                    f"{where}: channel {name!r} holds {spec.raw_dtype} counts; the wire protocol carries uint16 only")
        try:
            sensors_from_identification(self._channel_list())
        except (DeviceError, ConfigError) as exc:
            raise SessionFormatError(f"{where}: cannot rebuild the sensors from the stored calibration ({exc})") from None

    def _channel_list(self) -> list[dict[str, Any]]:
        return [{"name": c.name, "physical_name": c.physical_name, "units": c.units, "sensor": c.sensor,
                 "calibration": dict(c.calibration)} for c in self.session.channels.values()]

    # --- the source interface of SimulatedDaq ----------------------------------------------
    @property
    def n_samples(self) -> int | None:
        """Samples the device sends before it stops (None: endless, with ``loop``)."""
        return None if self.loop else self.recorded_samples

    @property
    def last_recorded_sample_end(self) -> int:
        """One past the last sample that is not in a gap (a trailing gap cannot be replayed)."""
        end = self.recorded_samples
        for s, e in zip(self._gap_starts[::-1].tolist(), self._gap_ends[::-1].tolist()):
            if e >= end > s:
                end = s
        return end

    def prepare(self) -> None:
        """Nothing to build: the first block is read on demand."""

    def identification(self) -> dict[str, Any]:
        """Identify reply of the replay device (channels, calibration and conditions of the session)."""
        return {**self._ident, "channels": [dict(c, calibration=dict(c["calibration"])) for c in self._ident["channels"]]}

    def _identification(self) -> dict[str, Any]:
        s = self.session
        recorded = s.devices.get("stream0", {}) if len(s.devices) >= 1 else {}
        ident: dict[str, Any] = {
            "device": "labrig replay",
            "kind": recorded.get("kind", "daq"),
            "serial": recorded.get("serial", "REPLAY"),
            "firmware": "replay-1.0",
            "protocol": protocol.PROTOCOL_VERSION,
            "sample_period_ns": int(s.sample_period_ns),
            "channels": self._channel_list(),
            "conditions": dict(s.conditions),
            "replay": {
                "path": str(Path(s.path).resolve()),
                "n_samples": int(self.recorded_samples),
                "gaps": int(len(self._gap_starts)),
                "loop": self.loop,
                "recorded_device": recorded.get("device", ""),
                "recorded_firmware": recorded.get("firmware", ""),
                "transport_urls": list(s.transport_urls),
            },
        }
        # Ground truth can be recomputed from the simulator URL; a looped replay is no longer that
        # simulation after its first pass, so it does not claim to be one.
        sim = recorded.get("simulation")
        if s.simulated and len(s.devices) == 1 and isinstance(sim, dict) and sim.get("url") and not self.loop:
            ident["simulation"] = dict(sim)
        return ident

    def counts(self, first: int, n: int) -> np.ndarray:
        """Raw counts ``(n, n_channels)`` uint16 of device samples ``first .. first+n-1`` (session order).

        Gap samples come back as stored (raw 0); the device does not send them (:meth:`sent_runs`).
        """
        first, n = int(first), int(n)
        out = np.empty((n, self.n_channels), dtype=np.uint16)
        total = self.recorded_samples
        pos = 0
        while pos < n:
            i = first + pos
            if self.loop:
                i %= total
            elif not 0 <= i < total:
                raise SessionError(f"{self.path}: replay asked for sample {i}, the session has {total}")
            block = self._cached(i, min(n - pos, total - i))
            out[pos:pos + len(block)] = block
            pos += len(block)
        return out

    def _cached(self, i: int, want: int) -> np.ndarray:
        c0 = self._cache_first
        if not c0 <= i < c0 + len(self._cache):
            stop = min(self.recorded_samples, i + self.cache_samples)
            raw = self.session.read(self.names, i, stop, raw=True)
            self._cache = np.column_stack([raw[name] for name in self.names]).astype(np.uint16, copy=False)
            self._cache_first = c0 = i
        return self._cache[i - c0:min(i - c0 + want, len(self._cache))]

    def sent_runs(self, first: int, n: int) -> list[tuple[int, int]]:
        """Runs ``(a, b)`` (relative to ``first``) of samples ``first .. first+n-1`` that are not in a gap."""
        first, n = int(first), int(n)
        total = self.recorded_samples
        runs: list[tuple[int, int]] = []
        pos = 0
        while pos < n:
            i = first + pos
            lo = i % total if self.loop else i
            hi = min(total, lo + (n - pos))
            if hi <= lo:
                break
            for a, b in self._runs_in(lo, hi):
                a, b = a - lo + pos, b - lo + pos
                if runs and runs[-1][1] == a:
                    runs[-1] = (runs[-1][0], b)
                else:
                    runs.append((a, b))
            pos += hi - lo
        return runs

    def _runs_in(self, lo: int, hi: int) -> list[tuple[int, int]]:
        starts, ends = self._gap_starts, self._gap_ends
        j0 = int(np.searchsorted(ends, lo, side="right"))
        j1 = int(np.searchsorted(starts, hi, side="left"))
        runs, pos = [], lo
        for s, e in zip(starts[j0:j1].tolist(), ends[j0:j1].tolist()):
            if s > pos:
                runs.append((pos, min(s, hi)))
            pos = max(pos, e)
        if pos < hi:
            runs.append((pos, hi))
        return runs

    def close(self) -> None:
        if self._owns and self.session is not None:
            self.session.close()

    def __enter__(self) -> "ReplaySource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ReplayDaq(SimulatedDaq):
    """:class:`SimulatedDaq` over a :class:`ReplaySource` that leaves out the session's gap samples.

    Everything else (commands, pacing, framing, faults) is the simulator's; only the samples inside
    a recorded gap are skipped, so the device counter jumps over them and a receiver records a gap.
    """

    def __init__(self, config: SimConfig, source: ReplaySource, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(config, clock=clock, source=source)

    def _frames(self, first: int, n: int) -> bytes:
        return b"".join(super(ReplayDaq, self)._frames(first + a, b - a) for a, b in self.signals.sent_runs(first, n))

    def close(self) -> None:
        self.signals.close()


# --- URLs ----------------------------------------------------------------------------------------
def replay_url(path: str | Path, *, rate: str = "real", loop: bool = False, **options: Any) -> str:
    """``replay:///abs/path/session.h5?rate=...&loop=...`` for a session file (path made absolute)."""
    query = {"rate": rate, "loop": "1" if loop else "0"}
    for key, value in options.items():
        query[key] = ("1" if value else "0") if isinstance(value, bool) else ("none" if value is None else str(value))
    return "replay://" + urllib.parse.quote(str(Path(path).resolve())) + "?" + urllib.parse.urlencode(query)


def parse_replay_url(url: str) -> tuple[Path, SimConfig, bool]:
    """Split a ``replay://`` URL into (session path, device config, loop); UsageError names a bad option."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme != "replay":
        raise UsageError(f"not a replay URL (expected replay:///path/session.h5?rate=real|max&loop=0|1): {url!r}")
    path = urllib.parse.unquote(parts.netloc + parts.path)
    if not path:
        raise UsageError(f"replay URL {url!r} names no session file; use replay:///abs/path/session.h5")
    query = urllib.parse.parse_qs(parts.query, keep_blank_values=True)
    loop = False
    sim_query = {}
    for key, values in query.items():
        if key not in _REPLAY_OPTIONS:
            raise UsageError(f"unknown replay option {key!r} in {url!r}; known: {', '.join(_REPLAY_OPTIONS)}")
        if key == "loop":
            text = values[-1].lower()
            if text not in ("0", "1", "true", "false", "yes", "no", "on", "off", ""):
                raise UsageError(f"replay option loop={values[-1]!r} must be 0 or 1")
            loop = text in ("1", "true", "yes", "on")
        else:
            sim_query[key] = values[-1]
    config = SimConfig.from_url("sim://rig?" + urllib.parse.urlencode(sim_query))
    return Path(path), config, loop


def open_replay_device(url: str) -> ReplayDaq:
    """The replay device behind a ``replay://`` URL (opens the session; SessionFormatError for a bad file)."""
    path, config, loop = parse_replay_url(url)
    return ReplayDaq(config, ReplaySource(path, loop=loop))


# --- pty -----------------------------------------------------------------------------------------
def serve_replay_pty(path: str | Path, rate: str = "real", loop: bool = False, *, duration_s: float | None = None,
                     announce: Callable[[str], None] | None = None, **options: Any) -> int:
    """Serve a replay of session ``path`` on a new pseudo-terminal until killed (or ``duration_s``).

    Prints the tty path on the first line of stdout (or calls ``announce``), like
    ``labrig simulate-device``; ``options`` are device options (``frame``, ``corrupt``, ``drop``, ...).
    The session is opened (and checked) before the path is announced.  Returns the samples sent.

    Over a pty use ``rate="real"``: at ``rate="max"`` the device outruns most readers and its output
    FIFO (:data:`labrig.drivers.ptysim.MAX_BACKLOG_BYTES`) then drops the oldest data, like a real one.
    """
    from labrig.drivers import ptysim

    _, config, url_loop = parse_replay_url(replay_url(path, rate=rate, loop=loop, **options))
    device = ReplayDaq(config, ReplaySource(path, loop=url_loop))
    try:
        return ptysim.serve_pty(config, device=device, duration_s=duration_s, announce=announce)
    finally:
        device.close()


# --- re-acquisition ------------------------------------------------------------------------------
def replay_to(path: str | Path, output: str | Path, *, rate: str = "max", loop: bool = False,
              n_samples: int | None = None, progress: Callable | None = None, handle_signals: bool = True,
              monitor: Any = None, **options: Any):
    """Re-acquire session ``path`` into a new session ``output`` through replay://, the decoder and
    :class:`labrig.acquisition.Acquisition` (the same chain as a live recording).

    Conditions, mechanism overrides, operator, notes and calibration come from the recorded session;
    a simulated session keeps its simulator URL, so the copy gets the same ground truth.

    Parameters
    ----------
    path, output : recorded session, new session file (must not exist)
    rate : ``"max"`` (as fast as the chain goes) or ``"real"`` (4098 samples/s)
    loop : repeat the session until ``n_samples`` (or Ctrl-C / SIGTERM without it)
    n_samples : samples to record; default the whole session up to its last recorded sample
    monitor : live view fed with every block (see :class:`labrig.acquisition.Acquisition`)

    Returns
    -------
    labrig.acquisition.AcquisitionResult
    """
    from labrig.acquisition import Acquisition
    from labrig.config import RigConfig
    from labrig.drivers.daq import DaqDevice, open_port
    from labrig.rig import CONDITION_FIELDS, Conditions

    with ReplaySource(path, loop=loop) as source:  # opens and checks the file: SessionFormatError first
        conditions = Conditions.from_record(source.session.conditions, where=str(path))
        if not conditions.known:  # recorded as unknown: the copy says so too
            stated = frozenset(k for k, v in conditions.as_dict().items() if v is not None)
            conditions = Conditions(**{**NOMINAL_CONDITIONS.as_dict(), **{k: getattr(conditions, k) for k in stated}})
        else:
            stated = frozenset(CONDITION_FIELDS)
        cfg = RigConfig(conditions=conditions, stated=stated,
                        mechanism=dict(source.session.rig.get("mechanism_overrides") or {}),
                        operator=source.session.operator, notes=source.session.notes,
                        source=f"recorded session {path}")
        target = n_samples if n_samples is not None else (None if loop else source.last_recorded_sample_end)
    if target is not None and target <= 0:
        raise UsageError(f"{path}: nothing to replay (no recorded samples before the end)")
    if Path(output).resolve() == Path(path).resolve():
        raise UsageError(f"replay output {output} is the recorded session itself; choose a new file")
    url = replay_url(path, rate=rate, loop=loop, **options)
    device = DaqDevice(open_port(url), url=url)
    try:
        return Acquisition(device, output, n_samples=target, config=cfg, progress=progress,
                           handle_signals=handle_signals, monitor=monitor).run()
    finally:
        device.close()


def replay_command(
    file: Path = typer.Argument(..., help="Recorded session file (.h5)."),
    pty: bool = typer.Option(False, "--pty", help="Serve the replay on a pseudo-terminal; prints the tty path on the first line."),
    rate: str = typer.Option("real", "--rate", help="real (4098 samples/s) | max (as fast as the reader takes)."),
    loop: bool = typer.Option(False, "--loop", help="Repeat the session endlessly."),
    to: Optional[Path] = typer.Option(None, "--to", help="Re-acquire the replay into this new session file."),
    as_json: bool = typer.Option(False, "--json", help="With --to: print the result as JSON."),
    force: bool = typer.Option(False, "--force", help="With --to: overwrite an existing (finished) session file."),
    live: bool = typer.Option(False, "--live", help="With --to: show the replay in a live view on a local web page (URL printed)."),
    live_port: int = typer.Option(0, "--live-port", help="Port of the live view on 127.0.0.1 (0: a free one)."),
    progress: Optional[bool] = typer.Option(None, "--progress/--no-progress", help="With --to: live progress line [on when stderr is a terminal]."),
) -> None:
    """Replay a recorded session: as a device on a pty (--pty), or re-acquired into a new session (--to)."""
    from labrig.cli_options import new_output

    if rate not in ("real", "max"):
        raise UsageError(f"--rate must be 'real' or 'max', got {rate!r}")
    if pty == (to is not None):
        raise UsageError("give exactly one of --pty (serve the replay on a pseudo-terminal) or --to OUT.h5 (re-acquire it)")
    if live and to is None:
        raise UsageError("--live shows a re-acquisition: give --to OUT.h5 (or watch a session with `labrig view FILE`)")
    if pty:
        serve_replay_pty(file, rate=rate, loop=loop)
        return
    if to.resolve() == file.resolve():
        raise UsageError(f"replay output {to} is the recorded session itself; choose a new file")
    new_output(to, force=force, option="--to", session=True)
    from labrig.progress import ProgressLine

    bar = ProgressLine(progress)
    try:
        if live:
            from labrig.live import record_live
            from labrig.live.run import chain

            result = record_live(lambda src: replay_to(file, to, rate=rate, loop=loop, monitor=src,
                                                       progress=chain(bar, src.progress)),
                                 port=live_port, title=f"replay of {file} into {to}")
        else:
            result = replay_to(file, to, rate=rate, loop=loop, progress=bar)
    finally:
        bar.close()
    if as_json:
        import json

        typer.echo(json.dumps(result.summary(), indent=2, default=str))
    else:
        typer.echo(result.describe(source=str(file)))
        for w in result.warnings:
            typer.echo(f"warning: {w}", err=True)
    if result.status != "complete":
        raise typer.Exit(1)

