"""Crash-safe HDF5 session files (format ``labrig-session`` version 1).

A session holds every channel of the rig on one sample clock (period
:data:`SAMPLE_PERIOD_NS` = 244 µs exactly).  The layout is documented in
``docs/session-format.md``; in short::

    /                 root attributes (format, status, conditions, rig, ...)
    /channels/<name>  1-D raw counts, index = sample index; attrs units, scale, offset, ...
    /events/<name>    int64 sample indices (e.g. ``crank_index``)
    /gaps             (k, 2) int64 rows of (first missing sample index, count)
    /devices          attributes: identification JSON per stream
    /truth            ground truth of simulated sessions (written at close)

Safety model
------------
* The HDF5 file is written in SWMR mode, so other processes can read it while it grows
  (:class:`SessionReader` with :meth:`SessionReader.refresh`).
* Every block also goes, *before* it reaches HDF5, into an append-only journal
  ``<file>.journal`` (length-prefixed, CRC-protected records, written with unbuffered
  ``os.write`` so a SIGKILL loses nothing already appended; ``os.fsync`` at least every
  ``flush_interval_s`` so a power loss loses at most that much).  :func:`recover` rebuilds a
  closed session from the journal.  After a successful close the journal is deleted.
* ``<file>.lock`` holds the writer PID while recording; a reader that finds
  ``status == "recording"`` but no live writer reports ``interrupted``.
* ENOSPC from the journal or from HDF5 raises :class:`labrig.errors.DiskFullError`; what was
  recorded before stays in the journal (and, best effort, in the HDF5 file).

Modules (one object each, like h5py's ``_hl``)::

    format    format name/version, statuses, channel spec, attribute schema, file layout
    files     fsync, ENOSPC, retrying open: the file-system helpers
    lock      the live-writer marker ``<file>.lock``
    journal   the crash journal ``<file>.journal`` and its records
    columns   channel data buffered and written by whole HDF5 chunks
    writer    SessionWriter
    reader    SessionReader, open_session
    recover   recover, recalibrate
"""
from __future__ import annotations

from labrig.rig import SAMPLE_PERIOD_NS, SAMPLE_PERIOD_S

from .columns import _ChannelColumns  # noqa: F401 - used by benchmarks/bench_session.py and tests
from .format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    STATUSES,
    ChannelSpec,
    journal_path,
    lock_path,
)
from .reader import SessionReader, open_session
from .recover import recalibrate, recover
from .writer import SessionWriter

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SAMPLE_PERIOD_NS",
    "SAMPLE_PERIOD_S",
    "STATUSES",
    "ChannelSpec",
    "SessionWriter",
    "SessionReader",
    "open_session",
    "recover",
    "recalibrate",
    "journal_path",
    "lock_path",
]
