"""The live-writer marker ``<file>.lock``: which process records a session, and whether it still runs."""
from __future__ import annotations

import json
import os
import socket
from pathlib import Path

from .format import lock_path


def _proc_start_ticks(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot (Linux), None if unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            data = fh.read()
        fields = data[data.rindex(b")") + 2 :].split()
        if fields[0] == b"Z":  # zombie: dead, not yet reaped
            return -1
        return int(fields[19])
    except (OSError, ValueError, IndexError):
        return None


def _writer_alive(path: Path) -> bool:
    """True when ``<path>.lock`` names a process that is still running."""
    try:
        info = json.loads(lock_path(path).read_text())
        pid = int(info["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    if info.get("host") not in (None, socket.gethostname()):
        return True  # cannot check a process on another host: assume it is alive
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    ticks = _proc_start_ticks(pid)
    if ticks == -1:
        return False
    if ticks is not None and info.get("start_ticks") is not None and ticks != info["start_ticks"]:
        return False  # PID reused by another process
    return True
