"""TDMS (NI LabVIEW, FlexLogger, DIAdem) -> :class:`Source`, with npTDMS (the optional ``tdms`` extra).

Channels are named ``group/channel`` (or just ``channel`` when that name is unique in the file). The
sample period comes from the channels' waveform property ``wf_increment`` (s), which must be the same for
every channel that has it; the unit from ``unit_string``. File, group and channel properties are kept as
metadata (times as ISO 8601 text). Limits: numeric channels only (strings, timestamps and DAQmx raw data
with scaling npTDMS cannot apply are refused by npTDMS); the whole file is read into memory.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from labrig.errors import ImportFileError, UsageError

from .core import Source


def _jsonable(value):
    if isinstance(value, (np.generic,)):
        return value.item() if not isinstance(value, np.datetime64) else str(value)
    if hasattr(value, "isoformat"):
        return value.isoformat()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def read_tdms(path: str | Path) -> Source:
    """Read a TDMS file (see the module docstring) into a :class:`Source`."""
    try:
        from nptdms import TdmsFile
    except ImportError:
        raise UsageError("TDMS import needs npTDMS, which is not installed: pip install 'labrig[tdms]'") from None
    path = Path(path)
    try:
        f = TdmsFile.read(path)
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise ImportFileError(f"{path}: not a readable TDMS file ({' '.join(str(exc).split())})") from None
    columns, units, aliases = {}, {}, {}
    meta = {"file_properties": {k: _jsonable(v) for k, v in f.properties.items()}, "groups": {}}
    increments = {}
    names_count: dict[str, int] = {}
    for g in f.groups():
        for ch in g.channels():
            names_count[ch.name] = names_count.get(ch.name, 0) + 1
    for g in f.groups():
        meta["groups"][g.name] = {"properties": {k: _jsonable(v) for k, v in g.properties.items()}, "channels": {}}
        for ch in g.channels():
            props = {k: _jsonable(v) for k, v in ch.properties.items()}
            meta["groups"][g.name]["channels"][ch.name] = props
            data = ch[:]
            if data.dtype.kind not in "iuf":
                continue  # strings, timestamps: not signals
            key = f"{g.name}/{ch.name}"
            columns[key] = np.asarray(data, dtype=np.float64)
            if names_count[ch.name] == 1:
                aliases[ch.name] = key
            if "unit_string" in ch.properties and str(ch.properties["unit_string"]).strip():
                units[key] = str(ch.properties["unit_string"]).strip()
            if "wf_increment" in ch.properties:
                increments[key] = float(ch.properties["wf_increment"])
    if not columns:
        raise ImportFileError(f"{path}: no numeric channels in the TDMS file")
    period = None
    if increments:
        vals = set(increments.values())
        if len(vals) > 1:
            raise ImportFileError(f"{path}: channels have different sample periods (wf_increment "
                                  f"{sorted(vals)} s); import the channels of one rate at a time")
        period = vals.pop()
    return Source(path=path, format="tdms", columns=columns, units=units, sample_period_s=period,
                  metadata=meta, aliases=aliases)
