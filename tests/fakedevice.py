"""A small scriptable DAQ for fault tests, on a real pseudo-terminal.

It speaks the wire protocol of ``docs/protocol.md`` through the per-byte reference framing of
``tests/refwire.py`` — nothing of ``labrig.drivers.protocol``, ``simulator`` or ``protocol_sim`` —
and misbehaves on request: silent after N frames with the port kept open, garbage instead of
frames, a counter that restarts (reset) or jumps backwards, a start reply that disagrees with the
first frame, more or fewer channels in the frames than it identifies, a slow sample clock.

The samples say which instant they are: sample ``k`` (counted from the start command, whatever
the counter says) is :func:`pattern` ``(k)``, so a test can read back where every recorded sample
really belongs (:func:`true_index`).
"""
from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty

import numpy as np

from labrig.drivers.sensors import DigitalChannel, default_sensors
from refwire import data_frame, message_frame, messages_in

SAMPLE_PERIOD_S = 0.000244
N_CHANNELS = 5  # accel, tach, current, strain_bridge, digital


def pattern(k: np.ndarray) -> np.ndarray:
    """Raw counts (n, 5) of instants ``k``: accel = 30720 + k mod 4096 and digital = k // 4096 encode
    ``k``; tach, current and strain move every sample near plausible levels (no health warning)."""
    k = np.asarray(k, dtype=np.int64)
    return np.column_stack([30720 + k % 4096, 35768 + (7 * k) % 512, 41768 + (13 * k) % 512,
                            32512 + (31 * k) % 512, (k // 4096) % 65536]).astype(np.uint16)


def true_index(raw: np.ndarray) -> np.ndarray:
    """The instant ``k`` each recorded (n, 5) row of :func:`pattern` counts came from."""
    raw = np.asarray(raw, dtype=np.int64)
    return raw[:, 4] * 4096 + raw[:, 0] - 30720


def identification() -> dict:
    """The identify reply: the rig's four sensors with default calibrations and the digital word."""
    channels = [s.describe() for s in default_sensors().values()] + [DigitalChannel().describe()]
    for ch in channels:
        ch.pop("scale", None)
        ch.pop("offset", None)
    return {"ok": True, "device": "labrig test fake DAQ", "kind": "daq", "serial": "FAKE-1", "firmware": "fake-1",
            "protocol": 1, "sample_period_ns": 244_000, "channels": channels}


class FakeDevice:
    """A scripted DAQ behind ``path`` (a pty slave), run from a thread; use as a context manager.

    Parameters
    ----------
    frame : samples per DATA frame
    speed : sample clock relative to the rig's 4098.36 Hz (1 = real time, 0.25 = slow); None sends
        as fast as the pty takes it
    first_counter : counter of the first frame after ``start``
    start_reply : ``first_sample`` the start reply announces (None: ``first_counter``, as it should)
    jump_after, jump_to : after ``jump_after`` frames the counter restarts at ``jump_to`` (a reset:
        0; a backwards jump: less than the counter reached); the instants keep counting
    silent_after : after this many frames send nothing more and answer no command (a hung
        device); the port stays open
    garbage_after : after this many frames send random bytes at the same byte rate instead of frames
    channels_sent : channels per instant in the DATA frames (None: the 5 it identifies)
    late_start_s : after ``start`` send nothing for this long (s) while the sample clock runs (a device still
        preparing), then the samples it took meanwhile at once, then real time
    """

    def __init__(self, *, frame: int = 32, speed: float | None = 1.0, first_counter: int = 0,
                 start_reply: int | None = None, jump_after: int | None = None, jump_to: int = 0,
                 silent_after: int | None = None, garbage_after: int | None = None,
                 channels_sent: int | None = None, late_start_s: float = 0.0) -> None:
        self.frame, self.speed = frame, speed
        self.first_counter, self.start_reply = first_counter, start_reply
        self.jump_after, self.jump_to = jump_after, jump_to
        self.silent_after, self.garbage_after = silent_after, garbage_after
        self.channels_sent = channels_sent
        self.late_start_s = late_start_s
        self.frames_sent = 0
        self.jumped_at_sample: int | None = None  # instant k of the first sample after the counter jump
        self.started_at: float | None = None
        self._rng = np.random.default_rng(5)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        attrs = termios.tcgetattr(self._slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-daq", daemon=True)

    def __enter__(self) -> "FakeDevice":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    # --- the device ------------------------------------------------------------------------
    def _hung(self) -> bool:
        return self.silent_after is not None and self.frames_sent >= self.silent_after

    def _run(self) -> None:
        pending = b""
        out = bytearray()
        streaming = False
        while not self._stop.is_set():
            readable, _, _ = select.select([self._master], [], [], 0.002)
            if readable:
                try:
                    pending += os.read(self._master, 65536)
                except (BlockingIOError, OSError):
                    pass
                *frames, pending = pending.split(b"\x00")
                for kind, seq, body in messages_in(frames):
                    if kind == 2 and not self._hung():
                        reply, streaming = self._answer(body, streaming)
                        out += message_frame(3, 0, seq, reply)
            if streaming:
                out += self._due_frames()
            while out:
                try:
                    del out[: os.write(self._master, out)]
                except (BlockingIOError, OSError):
                    break

    def _answer(self, body: dict, streaming: bool) -> tuple[dict, bool]:
        cmd = body.get("cmd")
        if cmd == "identify":
            return identification(), streaming
        if cmd == "start":
            self.started_at = time.monotonic()
            self._k = 0
            self._counter = self.first_counter
            first = self.first_counter if self.start_reply is None else self.start_reply
            return {"ok": True, "first_sample": first}, True
        if cmd == "stop":
            return {"ok": True, "last_sample": self._counter - 1}, False
        return {"ok": False, "error": f"unknown command {cmd!r}"}, streaming

    def _due_frames(self) -> bytes:
        if self._hung() or time.monotonic() - self.started_at < self.late_start_s:
            return b""
        if self.speed is None:
            due = self._k + 8 * self.frame
        else:
            due = int((time.monotonic() - self.started_at) * self.speed / SAMPLE_PERIOD_S)
        pieces = []
        while self._k + self.frame <= due and not self._hung():
            if self.jump_after is not None and self.frames_sent == self.jump_after:
                self._counter = self.jump_to
                self.jumped_at_sample = self._k
            samples = pattern(np.arange(self._k, self._k + self.frame))
            if self.channels_sent is not None:
                extra = np.full((self.frame, max(0, self.channels_sent - N_CHANNELS)), 32768, dtype=np.uint16)
                samples = np.hstack([samples, extra])[:, : self.channels_sent]
            wire = data_frame(0, self._counter, samples)
            if self.garbage_after is not None and self.frames_sent >= self.garbage_after:
                junk = self._rng.integers(1, 256, len(wire), dtype=np.uint8)
                junk[self._rng.random(len(wire)) < 1 / 200] = 0  # zeros cut the junk into "frames"
                wire = junk.tobytes()
            pieces.append(wire)
            self._k += self.frame
            self._counter += self.frame
            self.frames_sent += 1
        return b"".join(pieces)
