"""The session format: name and version, statuses, channel spec, attribute schema and the file layout."""
from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

import h5py
import numpy as np

from labrig._json import dumps
from labrig.errors import SessionError
from labrig.rig import Conditions

FORMAT_NAME = "labrig-session"
#: 2 (2026-12-16): CF attributes ``scale_factor`` / ``add_offset`` replace ``scale`` / ``offset``, and a
#: ``/channels/time`` dimension scale (so netCDF tools see physical values on a time axis). 1: the first.
FORMAT_VERSION = 2
#: Name of the time dimension scale in ``/channels`` (int64 sample index; CF-packed to seconds).
TIME_SCALE = "time"
STATUSES = ("recording", "complete", "interrupted", "failed")


# File-format bounds: SWMR needs the HDF5 1.10 superblock; capping the format at 1.10 keeps the files
# readable by every HDF5 tool from 1.10 on (h5dump, HDFView, MATLAB, older h5py builds).
_LIBVER = ("v110", "v110")


_FLAT_CONDITION_KEYS = ("speed_rpm", "clearance_mm", "coupler")


_JSON_ROOT_ATTRS = ("rig", "conditions", "transport_urls")


def journal_path(path: str | os.PathLike) -> Path:
    """Path of the journal that accompanies session ``path`` (``<file>.journal``)."""
    return Path(str(path) + ".journal")


def lock_path(path: str | os.PathLike) -> Path:
    """Path of the live-writer marker of session ``path`` (``<file>.lock``)."""
    return Path(str(path) + ".lock")


@dataclass(frozen=True)
class ChannelSpec:
    """One recorded channel.

    Physical value = ``scale * raw + offset`` in ``units``; the physical column name is
    ``physical_name`` (e.g. ``accel_m_s2``).  ``calibration`` holds the full calibration
    parameters (JSON-able, with units in the key names or values).
    """

    name: str
    physical_name: str
    units: str
    scale: float
    offset: float
    raw_dtype: str = "uint16"
    sensor: str = ""
    calibration: dict = field(default_factory=dict)


def _check_layout(channels: tuple[ChannelSpec, ...], sample_period_ns: int, chunk_samples: int) -> list[np.dtype]:
    """The raw dtypes of a new session's channels; SessionError for a layout the format cannot hold."""
    if not channels:
        raise SessionError("a session needs at least one channel")
    names = [c.name for c in channels]
    if len(set(names)) != len(names):
        raise SessionError(f"duplicate channel names in {names}")
    if TIME_SCALE in names:
        raise SessionError(f"{TIME_SCALE!r} is the name of the channels' time scale; name the channel otherwise")
    if int(sample_period_ns) <= 0:
        raise SessionError(f"sample_period_ns must be positive, got {sample_period_ns}")
    dtypes = [np.dtype(c.raw_dtype) for c in channels]
    for c, dt in zip(channels, dtypes):
        if dt.kind not in "iu":
            raise SessionError(f"channel {c.name}: raw_dtype must be an integer type, got {c.raw_dtype}")
        if dt.byteorder == ">" or (dt.byteorder == "=" and sys.byteorder == "big"):
            raise SessionError(f"channel {c.name}: raw_dtype must be little-endian (as on the wire), got {c.raw_dtype}")
    if int(chunk_samples) <= 0:
        raise SessionError(f"chunk_samples must be positive, got {chunk_samples}")
    return dtypes


def _session_meta(writer: Any, *, chunk_samples: int, rig: dict | None, conditions: Conditions | dict | None,
                  operator: str, notes: str, transport_urls: Sequence[str], simulated: bool) -> dict:
    """The journal's HEAD record of a new session: its root attributes and layout."""
    import labrig

    root_attrs = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "created_utc": _utc_now_iso(),
        "labrig_version": labrig.__version__,
        "sample_period_ns": writer.sample_period_ns,
        "sample_period_s": writer.sample_period_ns / 1e9,
        "status": "recording",
        "status_reason": "",
        "operator": operator,
        "notes": notes,
        "transport_urls": list(transport_urls),
        "simulated": bool(simulated),
        "rig": dict(rig or {}),
        "conditions": conditions.as_dict() if isinstance(conditions, Conditions) else dict(conditions or {}),
    }
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "root_attrs": root_attrs,
        "channels": [asdict(c) for c in writer.channels],
        "event_names": list(writer.event_names),
        "chunk_samples": int(chunk_samples),
        "devices": writer._devices,
    }


def _add_gap_row(rows: list[list[int]], reasons: list[str], first: int, count: int, reason: str) -> int:
    """Add a gap to the gap table ``rows`` / ``reasons`` (merged into the last row when adjacent, the
    reasons joined with "; "); returns the index of the row that holds it."""
    if rows and rows[-1][0] + rows[-1][1] == first:
        rows[-1][1] += count
        if reasons[-1] != reason:
            reasons[-1] = f"{reasons[-1]}; {reason}"
    else:
        rows.append([first, count])
        reasons.append(reason)
    return len(rows) - 1


def _utc_now_iso() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _dumps(obj: Any) -> str:
    return dumps(obj)


def _attr_value(value: Any) -> Any:
    """Convert a Python value to something h5py stores as a plain attribute."""
    if isinstance(value, (dict, list, tuple)):
        return _dumps(value)
    if isinstance(value, bool):
        return np.bool_(value)
    if value is None:
        return ""
    return value


def _write_root_attrs(attrs: h5py.AttributeManager, values: dict) -> None:
    for key, value in values.items():
        attrs[key] = _attr_value(value)
        if key == "conditions" and isinstance(value, dict):
            for flat in _FLAT_CONDITION_KEYS:
                if flat in value and value[flat] is not None:
                    attrs[flat] = _attr_value(value[flat])


def _create_layout(f: h5py.File, meta: dict) -> None:
    """Create every group/dataset and the initial attributes (before SWMR starts), in this version's layout
    (also when :func:`labrig.session.recover` rebuilds an older writer's journal)."""
    _write_root_attrs(f.attrs, {**meta["root_attrs"], "format_version": np.int64(FORMAT_VERSION)})
    chunk = int(meta["chunk_samples"])
    grp = f.create_group("channels")
    grp.attrs["order"] = _dumps([ch["name"] for ch in meta["channels"]])  # HDF5 lists names alphabetically
    for ch in meta["channels"]:
        ds = grp.create_dataset(
            ch["name"], shape=(0,), maxshape=(None,), chunks=(chunk,), dtype=np.dtype(ch["raw_dtype"]),
            fillvalue=0,
        )
        ds.attrs["units"] = ch["units"]
        ds.attrs["physical_name"] = ch["physical_name"]
        ds.attrs["long_name"] = ch["physical_name"]
        ds.attrs["scale_factor"] = float(ch["scale"])  # CF packing: physical = scale_factor * raw + add_offset
        ds.attrs["add_offset"] = float(ch["offset"])
        ds.attrs["sensor"] = ch["sensor"]
        ds.attrs["calibration"] = _dumps(ch["calibration"])
        ds.attrs["raw_dtype"] = np.dtype(ch["raw_dtype"]).name
    _create_time_scale(grp, chunk, int(meta["root_attrs"]["sample_period_ns"]))
    ev = f.create_group("events")
    for name in meta["event_names"]:
        ds = ev.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(1024,), dtype=np.int64)
        ds.attrs["units"] = "sample index"
    gaps = f.create_dataset("gaps", shape=(0, 2), maxshape=(None, 2), chunks=(256, 2), dtype=np.int64)
    gaps.attrs["columns"] = _dumps(["first_sample", "count"])
    gaps.attrs["fill_raw"] = 0
    dev = f.create_group("devices")
    for stream, ident in (meta.get("devices") or {}).items():
        dev.attrs[stream] = _dumps(ident)


def _create_time_scale(grp: h5py.Group, chunk: int, sample_period_ns: int) -> h5py.Dataset:
    """``/channels/time``: the sample index (int64), CF-packed to seconds, as the dimension scale of every
    channel. Attached here, before SWMR starts (attaching writes attributes, which SWMR forbids); it then
    grows with the channels (:class:`labrig.session.columns._ChannelColumns`). A linear ramp, stored with
    shuffle + gzip it costs about 0.1 byte per sample."""
    t = grp.create_dataset(TIME_SCALE, shape=(0,), maxshape=(None,), chunks=(chunk,), dtype=np.int64,
                           shuffle=True, compression="gzip", compression_opts=1)
    t.attrs["units"] = "s"
    t.attrs["scale_factor"] = sample_period_ns / 1e9
    t.attrs["add_offset"] = 0.0
    t.attrs["long_name"] = "time since the first sample"
    t.attrs["standard_name"] = "time"
    t.attrs["axis"] = "T"
    t.make_scale(TIME_SCALE)
    for name in grp:
        if name != TIME_SCALE:
            grp[name].dims[0].attach_scale(t)
            grp[name].dims[0].label = TIME_SCALE
    return t


def _time_scale(f: h5py.File) -> h5py.Dataset | None:
    """The time dimension scale of a version >= 2 session (None in version 1 files)."""
    ds = f["channels"].get(TIME_SCALE)
    return ds if isinstance(ds, h5py.Dataset) and h5py.h5ds.is_scale(ds.id) else None


def _finalize(f: h5py.File, *, status: str, reason: str, n_samples: int, extra_attrs: dict,
              devices: dict | None, truth: dict | None, truth_attrs: dict | None,
              gap_reasons: list) -> None:
    """Write what cannot change in SWMR mode: status, deferred attrs, devices, truth."""
    _write_root_attrs(f.attrs, extra_attrs)
    if devices:
        dev = f.require_group("devices")
        for stream, ident in devices.items():
            dev.attrs[stream] = _dumps(ident)
    if truth is not None:
        if "truth" in f:
            del f["truth"]
        tg = f.create_group("truth")
        for name, arr in truth.items():
            tg.create_dataset(name, data=np.asarray(arr))
        for key, value in (truth_attrs or {}).items():
            tg.attrs[key] = _attr_value(value)
    f["gaps"].attrs["reasons"] = _dumps(gap_reasons)
    f.attrs["n_samples"] = np.int64(n_samples)
    f.attrs["status_reason"] = reason
    f.attrs["status"] = status  # last: a file that says complete has everything
    f.attrs["closed_utc"] = _utc_now_iso()


def _load_json_attr(attrs: h5py.AttributeManager, key: str, default: Any) -> Any:
    if key not in attrs:
        return default
    value = attrs[key]
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str):
        try:
            return json.loads(value) if value else default
        except ValueError:
            return value
    return value


def _str_attr(attrs: h5py.AttributeManager, key: str, default: str = "") -> str:
    if key not in attrs:
        return default
    value = attrs[key]
    return value.decode() if isinstance(value, bytes) else str(value)


def _py(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
