"""Driver for the rig's DAQ over an injected serial transport.

The transport is anything with pyserial's ``Serial`` interface (``read``, ``write``, ``in_waiting``,
``close``): a real port, ``socket://``, ``rfc2217://``, ``loop://`` or the simulator's ``sim://``, all
opened with :func:`open_port`. The driver speaks :mod:`labrig.drivers.protocol`.
"""
from __future__ import annotations

import logging
import threading
from pathlib import Path
import time
from typing import Any

import serial

import labrig.drivers  # noqa: F401  (registers sim://)
from labrig.drivers import protocol
from labrig.drivers.sensors import Sensor, sensors_from_identification
from labrig.errors import DeviceError, DisconnectedError, LabrigError, ProtocolError, UsageError

log = logging.getLogger(__name__)

DEFAULT_READ_TIMEOUT_S = 0.05
STREAM_BATCH_S = 0.25  # while streaming, let frames collect: ~4 decodes/s instead of one per frame (CPU)
STREAM_BATCH_BYTES = 16_384
#: While a batch collects, the port is emptied whenever this much waits: a Linux tty holds only ~12 KiB
#: (``in_waiting`` shows at most 4095 B), about what a 4098 Hz stream (43 kB/s) sends in STREAM_BATCH_S, so
#: a port read only once per batch drains a backlog (a late start, a busy host) slowly or never.
PORT_DRAIN_BYTES = 2048
STREAM_POLL_S = 0.01  # how often a batch wait looks whether the batch is there (a fast device fills it sooner)
MAX_READ_BYTES = 1 << 20
#: A counter at most this many samples behind the expected one is a stale or duplicated frame (dropped);
#: further back it is a discontinuity (a reset, a brown-out). 256 samples = 62 ms = 8 frames of 32.
STALE_WINDOW_SAMPLES = 256
#: A counter at most this many samples ahead follows lost samples (a gap of exactly that many); further
#: ahead it is a discontinuity. 2**18 samples = 64 s (the acquisition narrows it to what its watchdog lets pass:
#: :attr:`DaqDevice.gap_window_samples`).
GAP_WINDOW_SAMPLES = 1 << 18


def open_port(url: str, *, baudrate: int = 921_600, timeout: float = DEFAULT_READ_TIMEOUT_S):
    """Open a serial port or URL with pyserial (device path, socket://, rfc2217://, loop://, sim://).

    Raises
    ------
    DeviceError
        One line naming the port and what to try (``labrig ports`` lists what is there).
    """
    if not url:
        raise UsageError("no port given: pass --port URL (see `labrig ports`) or --simulate")
    _check_spy_log(url)
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout)
    except LabrigError:  # a bad option of a labrig URL (sim://, replay://): the user's input, not the cable
        raise
    except (serial.SerialException, ValueError, OSError) as exc:
        raise DeviceError(f"cannot open port {url!r}: {exc}; check the cable and the name (`labrig ports` lists ports)") from None


def _check_spy_log(url: str) -> None:
    """pyserial's ``spy://PORT?file=LOG`` opens LOG with mode "w": refuse an existing LOG (it would be emptied)."""
    if not url.startswith("spy://"):
        return
    import urllib.parse

    for value in urllib.parse.parse_qs(urllib.parse.urlsplit(url).query).get("file", []):
        if Path(value).exists():
            raise UsageError(f"spy log file {value} already exists and would be emptied; give a new file name")


class DaqDevice:
    """One DAQ stream over a transport.

    Parameters
    ----------
    transport : pyserial-like object
    url : str, for messages and session metadata
    identification : dict, optional
        For a free-running device that streams without commands (and for ``loop://`` tests): the
        identification to assume; no identify/start/stop commands are sent then.
    reply_timeout_s : float
        How long to wait for a command's reply.
    """

    def __init__(self, transport, *, url: str = "", identification: dict[str, Any] | None = None,
                 reply_timeout_s: float = 2.0) -> None:
        self.transport = transport
        self.url = url
        self.passive = identification is not None
        self.identification: dict[str, Any] | None = identification
        self.reply_timeout_s = reply_timeout_s
        #: forward counter jumps up to this many samples are gaps, longer ones discontinuities (from the next start)
        self.gap_window_samples = GAP_WINDOW_SAMPLES
        self.decoder = self._new_decoder()
        self._seq = 0
        self._pending: list[protocol.DecodeResult] = []
        self._streaming = self.passive
        self._lost_port: Exception | None = None
        self._wake = threading.Event()
        #: host time (time.monotonic, s) at which the bytes of the latest read had all arrived
        self.received_at = 0.0
        self.sensors: dict[str, Sensor] = {}
        if identification is not None:
            self.sensors = sensors_from_identification(identification["channels"])

    def _new_decoder(self) -> protocol.StreamDecoder:
        return protocol.StreamDecoder(stale_window=STALE_WINDOW_SAMPLES, gap_window=self.gap_window_samples)

    # --- commands -------------------------------------------------------------------------
    def command(self, body: dict[str, Any]) -> dict[str, Any]:
        """Send one command and return its reply body; DeviceError on timeout or an error reply."""
        if self.passive:
            raise DeviceError(f"{self.url}: device is free-running (no command channel); cannot send {body.get('cmd')!r}")
        self._seq = (self._seq + 1) % 65536
        seq = self._seq
        self._write(protocol.encode_message(protocol.COMMAND, 0, seq, body))
        deadline = time.monotonic() + self.reply_timeout_s
        while time.monotonic() < deadline:
            result = self._read_decode()
            reply = None
            for msg in result.messages:
                if msg.kind == protocol.REPLY and msg.seq == seq:
                    reply = msg.body
            if result.blocks or result.gaps or result.discontinuities or result.corrupt_frames:
                self._pending.append(result)
            if reply is not None:
                if not reply.get("ok", False):
                    raise DeviceError(f"{self.url}: device refused {body.get('cmd')!r}: {reply.get('error', 'no reason given')}")
                return reply
        raise DeviceError(
            f"{self.url}: no reply to {body.get('cmd')!r} within {self.reply_timeout_s:g} s — is the device "
            "powered, on this port, and speaking the labrig protocol?"
        )

    def identify(self) -> dict[str, Any]:
        """Ask the device who it is; builds the channel sensors from the reply."""
        if self.passive:
            return self.identification
        reply = self.command({"cmd": "identify"})
        for key in ("channels", "sample_period_ns"):
            if key not in reply:
                raise DeviceError(f"{self.url}: identify reply lacks {key!r}; firmware too old for labrig?")
        if reply.get("protocol") != protocol.PROTOCOL_VERSION:
            raise DeviceError(f"{self.url}: device speaks protocol {reply.get('protocol')}, labrig speaks {protocol.PROTOCOL_VERSION}")
        reply.pop("ok", None)
        self.identification = reply
        self.sensors = sensors_from_identification(reply["channels"])
        log.debug("%s: %s %s, %d channels, sample period %s ns", self.url, reply.get("model", "device"),
                 reply.get("serial", ""), len(reply["channels"]), reply["sample_period_ns"])
        return reply

    def start(self) -> int:
        """Start streaming; returns the device counter of the first sample."""
        if self.passive:
            return 0
        self.decoder = self._new_decoder()
        self._pending.clear()
        first = int(self.command({"cmd": "start"}).get("first_sample", 0))
        self._streaming = True
        log.debug("%s: streaming from device sample %d", self.url, first)
        return first

    def interrupt(self) -> None:
        """Cut a batch wait short (thread-safe): a reader blocked in :meth:`read` returns promptly."""
        self._wake.set()

    def stop(self) -> None:
        """Stop streaming. What has arrived but not been read is dropped, not decoded: a fast device
        may be megabytes ahead, and nothing after a stop belongs to the recording."""
        self._streaming = False
        if self.passive:
            return
        try:
            self.transport.reset_input_buffer()
        except Exception:  # noqa: BLE001 - e.g. termios.error on an unplugged pty: the stop command below reports it
            pass
        self.decoder = self._new_decoder()  # no partial frame from before the drop
        self._pending.clear()
        try:
            self.command({"cmd": "stop"})
        except (DeviceError, DisconnectedError):
            pass  # stopping a device that went away is not an error of its own

    # --- data -----------------------------------------------------------------------------
    def read(self) -> protocol.DecodeResult:
        """Whatever the device sent since the last call (waits up to the transport timeout)."""
        if self._pending:
            return self._pending.pop(0)
        if self._lost_port is not None:
            raise DisconnectedError(f"{self.url}: port lost ({self._lost_port}); check the cable and that the device is powered")
        return self._read_decode()

    def _read_decode(self) -> protocol.DecodeResult:
        chunks: list[bytes] = []
        total = 0
        try:
            if self._streaming:  # let a batch of frames collect: one decode per batch, not per frame
                deadline = time.monotonic() + STREAM_BATCH_S
                while total < STREAM_BATCH_BYTES and not self._wake.is_set():
                    remaining = deadline - time.monotonic()
                    if self.transport.in_waiting >= PORT_DRAIN_BYTES:
                        chunk = self.transport.read(self.transport.in_waiting)
                        chunks.append(chunk)
                        total += len(chunk)
                        if chunk and remaining > 0:
                            continue
                    if remaining <= 0:
                        break
                    self._wake.wait(min(remaining, STREAM_POLL_S))
            # take everything waiting (a tty hands it over a few KiB at a time); only what is waiting is
            # read, so nothing already received is lost if the port then goes away
            while total < MAX_READ_BYTES:
                waiting = self.transport.in_waiting
                chunk = self.transport.read(waiting) if waiting else b""
                if not chunk:  # nothing waiting, or a count the port did not honour: do not spin on it
                    break
                chunks.append(chunk)
                total += len(chunk)
            if not chunks:
                chunks.append(self.transport.read(1))  # nothing there: wait up to the port timeout
            self.received_at = time.monotonic()
        except (serial.SerialException, OSError) as exc:
            if not chunks:
                raise DisconnectedError(f"{self.url}: port lost ({exc}); check the cable and that the device is powered") from None
            self._lost_port = exc  # deliver what arrived first; report the loss on the next read
        data = b"".join(chunks)
        return self.decoder.feed(data)

    def _write(self, data: bytes) -> None:
        try:
            self.transport.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DisconnectedError(f"{self.url}: cannot write to port ({exc}); is it still connected?") from None

    def close(self) -> None:
        try:
            self.transport.close()
        except (serial.SerialException, OSError):
            pass

    @property
    def channel_names(self) -> list[str]:
        return [c["name"] for c in (self.identification or {}).get("channels", [])]


__all__ = ["DaqDevice", "open_port", "ProtocolError"]
