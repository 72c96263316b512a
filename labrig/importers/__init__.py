"""``labrig import``: recordings in the formats labs already have, into labrig sessions.

=========  ==============================  =========================================================
format     suffixes                        module
=========  ==============================  =========================================================
CSV/TSV    ``.csv`` ``.tsv`` ``.txt``      :mod:`labrig.importers.csv` (scope / DAQ exports)
TDMS       ``.tdms``                       :mod:`labrig.importers.tdms` (npTDMS, optional extra)
MATLAB     ``.mat``                        :mod:`labrig.importers.mat` (v4/v5/v7 scipy, v7.3 h5py)
WAV        ``.wav``                        :mod:`labrig.importers.wav` (scipy.io.wavfile)
=========  ==============================  =========================================================

Every format is read into a :class:`~labrig.importers.core.Source`, which
:func:`~labrig.importers.core.write_session` writes through :class:`labrig.session.SessionWriter`
(see docs/interchange.md).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from labrig.errors import ImportFileError, UsageError

from .core import CHANNELS, UNITS, ChannelMap, Source, write_session

FORMATS = {".csv": "csv", ".tsv": "csv", ".txt": "csv", ".tdms": "tdms", ".mat": "mat", ".wav": "wav"}

#: Default channel map for files whose columns carry labrig's physical names (``labrig export``).
_LABRIG_NAMES = {phys: name for name, (phys, _, _) in CHANNELS.items() if name != "index"}

__all__ = ["CHANNELS", "FORMATS", "UNITS", "ChannelMap", "Source", "import_file", "read_source", "summary_line",
           "write_session"]


def read_source(path: str | os.PathLike, *, fmt: str | None = None, time_column: str | None = None) -> Source:
    """Read ``path`` with the reader of its format (``fmt`` or the suffix)."""
    path = Path(path)
    if not path.is_file():
        raise ImportFileError(f"{path}: no such file")
    fmt = fmt or FORMATS.get(path.suffix.lower())
    if fmt == "csv":
        from .csv import read_csv

        return read_csv(path, time_column=time_column)
    if fmt == "tdms":
        from .tdms import read_tdms

        return read_tdms(path)
    if fmt == "mat":
        from .mat import read_mat

        return read_mat(path, time_column=time_column)
    if fmt == "wav":
        from .wav import read_wav

        return read_wav(path)
    what = f"--format {fmt!r}" if fmt else f"suffix {path.suffix or '(none)'!r}"
    raise UsageError(f"{path}: unknown format ({what}); labrig imports {', '.join(sorted(FORMATS))} files "
                     "(or give --format csv|tdms|mat|wav)")


def import_file(path: str | os.PathLike, output: str | os.PathLike, maps: Sequence[str | ChannelMap] = (), *,
                fmt: str | None = None, time_column: str | None = None, rate_hz: float | None = None,
                conditions: Mapping[str, Any] | None = None, calibration: Mapping[str, Mapping[str, Any]] | None = None,
                operator: str = "", notes: str = "", force: bool = False,
                index_threshold: float | None = None) -> dict:
    """Import one file into a new session; returns a summary (see :func:`write_session`).

    ``maps``: ``CHANNEL=COLUMN[:UNIT[*FACTOR][+OFFSET]]`` entries; left out, a file whose columns have
    labrig's physical names (``accel_m_s2``, ..., as ``labrig export`` writes them) maps itself.
    """
    source = read_source(path, fmt=fmt, time_column=time_column)
    parsed = [m if isinstance(m, ChannelMap) else ChannelMap.parse(m) for m in maps]
    if not parsed:
        derived = "strain_bridge_V" in source.columns  # strain_microstrain is then derived from it: not a channel
        parsed = [ChannelMap(_LABRIG_NAMES[c], c) for c in source.columns
                  if c in _LABRIG_NAMES and not (derived and c == "strain_microstrain")]
        if not parsed:
            raise UsageError(f"{path}: give a channel map, e.g. --map accel=COLUMN:UNIT (columns: "
                             f"{', '.join(map(repr, source.columns))})")
    return write_session(source, output, parsed, rate_hz=rate_hz, conditions=conditions, calibration=calibration,
                         operator=operator, notes=notes, force=force, index_threshold=index_threshold)


def summary_line(summary: Mapping[str, Any]) -> str:
    """One line describing an import's summary (:func:`import_file`'s result), as ``labrig import`` prints it.

    >>> summary_line({"path": "run.h5", "n_samples": 4098, "sample_period_ns": 244000, "channels": ["accel"],
    ...               "crank_index_pulses": 2, "gap_samples": 0, "resampled": None})
    'run.h5: 4098 samples at 4098.36 Hz (accel), 2 crank index pulses'
    """
    rs = summary["resampled"]
    return (f"{summary['path']}: {summary['n_samples']} samples at {1e9 / summary['sample_period_ns']:.6g} Hz "
            f"({', '.join(summary['channels'])}), {summary['crank_index_pulses']} crank index pulses"
            + (f", {summary['gap_samples']} gap samples" if summary["gap_samples"] else "")
            + (f"; resampled from {rs['from_rate_Hz']:.6g} Hz (anti-alias filtered)" if rs else ""))
