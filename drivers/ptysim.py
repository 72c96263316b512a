"""Serve a simulated rig DAQ on a pseudo-terminal, so tests and users cross a real tty.

``labrig simulate-device`` runs :func:`serve_pty`: it prints the slave path (e.g. ``/dev/pts/5``) on
the first line of stdout, then plays the device until killed, until ``disconnect_after`` (it then
closes the pty, like an unplugged cable) or until ``duration_s``.
"""
from __future__ import annotations

import logging
import array
import errno
import fcntl
import os
import select
import sys
import termios
import time
import tty
from typing import Callable

from labrig.drivers.simulator import SimConfig, SimulatedDaq

log = logging.getLogger(__name__)

MAX_BACKLOG_BYTES = 1 << 20  # a real device's output FIFO; beyond it the oldest data is lost


def open_pty() -> tuple[int, int, str]:
    """Open a raw pseudo-terminal pair; returns (master fd, slave fd, slave path)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    attrs = termios.tcgetattr(slave)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(slave, termios.TCSANOW, attrs)
    return master, slave, os.ttyname(slave)


def serve_pty(config: SimConfig, *, duration_s: float | None = None,
              announce: Callable[[str], None] | None = None, poll_s: float = 0.002, source=None,
              device: SimulatedDaq | None = None) -> int:
    """Run the simulated device on a new pty until done; returns the number of samples sent.

    ``source`` replaces the simulated physics (see :class:`~labrig.drivers.simulator.SimulatedDaq`);
    ``device`` replaces the whole device (e.g. a replay device that skips recorded gaps).
    """
    device = device if device is not None else SimulatedDaq(config, source=source)
    prepare = getattr(getattr(device, "signals", None), "prepare", None)
    if prepare is not None:
        prepare()  # compile/build before the port exists: no command to this device waits for it
    master, slave, path = open_pty()
    (announce or (lambda p: (print(p, flush=True))))(path)
    backlog = bytearray()
    t_end = None if duration_s is None else time.monotonic() + duration_s
    os.set_blocking(master, False)
    disconnected = False
    try:
        while t_end is None or time.monotonic() < t_end:
            readable, _, _ = select.select([master], [], [], poll_s)
            if readable:
                try:
                    data = os.read(master, 65536)
                except OSError as exc:
                    if exc.errno in (errno.EAGAIN, errno.EIO):
                        data = b""
                    else:
                        raise
                if data:
                    device.receive(data)
            try:
                # at rate=max the device waits for the reader instead of overflowing its FIFO
                if config.rate != "max" or len(backlog) < MAX_BACKLOG_BYTES // 16:
                    backlog += device.produce()
            except Exception:  # noqa: BLE001 - disconnect_after reached: behave like an unplugged cable
                break
            if device.disconnected:
                _drain(master, backlog, timeout_s=1.0)
                _wait_until_read(slave, timeout_s=3.0)  # then the cable goes: what was sent has arrived
                disconnected = True
                break
            if len(backlog) > MAX_BACKLOG_BYTES:
                del backlog[: len(backlog) - MAX_BACKLOG_BYTES]
            while backlog:
                try:
                    n = os.write(master, backlog)
                except BlockingIOError:
                    break
                del backlog[:n]
    finally:
        os.close(master)
        os.close(slave)
        if disconnected:
            print("disconnected", flush=True)  # lets a test time how fast the reader notices
            log.debug("simulated device on %s disconnected (disconnect_after)", path)
    return device.sent_samples


def _drain(fd: int, backlog: bytearray, timeout_s: float) -> None:
    """Write out what is left (the reader may be slow), for at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while backlog and time.monotonic() < deadline:
        _, writable, _ = select.select([], [fd], [], 0.01)
        if writable:
            try:
                del backlog[: os.write(fd, backlog)]
            except BlockingIOError:
                pass


def _wait_until_read(slave: int, timeout_s: float, quiet_s: float = 0.3) -> None:
    """Wait until the reader has taken what is queued on the tty: FIONREAD on the slave side stays 0
    for ``quiet_s`` (the kernel refills the read buffer from its flip buffer after each read, by a worker
    thread that a loaded machine can delay for tens of ms: 50 ms lost the last frames under load)."""
    deadline = time.monotonic() + timeout_s
    buf = array.array("i", [0])
    empty_since = None
    while time.monotonic() < deadline:
        try:
            fcntl.ioctl(slave, termios.FIONREAD, buf, True)
        except OSError:
            return
        now = time.monotonic()
        if buf[0] == 0:
            empty_since = empty_since or now
            if now - empty_since >= quiet_s:
                return
        else:
            empty_since = None
        time.sleep(0.005)


def main(argv: list[str] | None = None) -> None:  # python -m labrig.drivers.ptysim URL
    url = (argv or sys.argv[1:] or ["sim://rig"])[0]
    serve_pty(SimConfig.from_url(url))


if __name__ == "__main__":
    main()
