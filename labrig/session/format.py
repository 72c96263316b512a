"""The session format: name and version, statuses, channel spec, attribute schema and the file layout."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labrig._json import dumps

FORMAT_NAME = "labrig-session"
FORMAT_VERSION = 1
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
    """Create every group/dataset and the initial attributes (before SWMR starts)."""
    _write_root_attrs(f.attrs, meta["root_attrs"])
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
        ds.attrs["scale"] = float(ch["scale"])
        ds.attrs["offset"] = float(ch["offset"])
        ds.attrs["sensor"] = ch["sensor"]
        ds.attrs["calibration"] = _dumps(ch["calibration"])
        ds.attrs["raw_dtype"] = np.dtype(ch["raw_dtype"]).name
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
