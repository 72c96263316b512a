"""What a session file must hold, checked when it is opened: every attribute and table the reader uses.

A file that breaks a rule (edited by hand, damaged, written by something else) is refused with one
line naming the rule, instead of failing later, deep in an analysis. The rules are those of
``docs/session-format.md``; the test conditions are checked by :class:`labrig.rig.Conditions`, the one
validator of conditions. Conditions that are missing or ``null`` are unknown (a recording from a real
port may not know them) and accepted.
"""
from __future__ import annotations

import json
import math
from typing import Any

import h5py
import numpy as np

from labrig.errors import ConfigError
from labrig.rig import SAMPLE_PERIOD_NS, Conditions

from .format import _FLAT_CONDITION_KEYS, FORMAT_VERSION, STATUSES, TIME_SCALE, ChannelSpec, _py


class Invalid(Exception):
    """What is wrong with a session file (the reader turns it into a one-line SessionFormatError)."""


def _is_int(value: Any) -> bool:
    return np.ndim(value) == 0 and isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_real(value: Any) -> bool:
    return (np.ndim(value) == 0 and isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)) and math.isfinite(float(value)))


def text_attr(attrs: h5py.AttributeManager, key: str, where: str, default: str = "") -> str:
    """A string attribute (``default`` when absent)."""
    if key not in attrs:
        return default
    value = attrs[key]
    if isinstance(value, bytes):
        value = value.decode(errors="replace")
    if not isinstance(value, str):
        raise Invalid(f"{where} attribute {key!r} must be text, got {_shown(value)}")
    return value


def json_attr(attrs: h5py.AttributeManager, key: str, where: str, kind: type, default: Any) -> Any:
    """A JSON attribute that must decode to ``kind`` (dict or list); ``default`` when absent or empty."""
    text = text_attr(attrs, key, where)
    if key not in attrs or not text:
        return default
    try:
        value = json.loads(text)
    except ValueError:
        raise Invalid(f"{where} attribute {key!r} is not valid JSON ({_shown(text)})") from None
    if not isinstance(value, kind):
        raise Invalid(f"{where} attribute {key!r} must be a JSON {'object' if kind is dict else 'list'}, "
                      f"got {_shown(value)}")
    return value


def _shown(value: Any) -> str:
    text = repr(_py(value))
    return text if len(text) <= 60 else text[:57] + "..."


def root(attrs: h5py.AttributeManager) -> dict:
    """The root attributes the reader uses, checked: status, sample period, conditions, rig, transport URLs."""
    status = text_attr(attrs, "status", "root", "recording")
    if status not in STATUSES:
        raise Invalid(f"status must be one of {', '.join(STATUSES)}, got {_shown(status)}")
    version = attrs.get("format_version", 0)
    if not _is_int(version) or version < 0:
        raise Invalid(f"format_version must be a non-negative integer, got {_shown(version)}")
    period = attrs.get("sample_period_ns", SAMPLE_PERIOD_NS)
    if not _is_int(period) or period <= 0:
        raise Invalid(f"sample_period_ns must be a positive integer number of ns, got {_shown(period)}")
    if "n_samples" in attrs and (not _is_int(attrs["n_samples"]) or attrs["n_samples"] < 0):
        raise Invalid(f"n_samples must be a non-negative integer, got {_shown(attrs['n_samples'])}")
    urls = json_attr(attrs, "transport_urls", "root", list, [])
    if not all(isinstance(u, str) for u in urls):
        raise Invalid(f"transport_urls must be a JSON list of text, got {_shown(urls)}")
    return {"status": status, "format_version": int(version), "sample_period_ns": int(period),
            "conditions": conditions(attrs), "rig": json_attr(attrs, "rig", "root", dict, {}),
            "transport_urls": urls}


def conditions(attrs: h5py.AttributeManager) -> dict:
    """The test conditions: the JSON attribute and its flat copies, which must agree, checked by Conditions."""
    cond = dict(json_attr(attrs, "conditions", "root", dict, {}))
    for key in _FLAT_CONDITION_KEYS:
        if key not in attrs:
            continue
        flat = _py(attrs[key])
        if cond.get(key) is None:
            cond[key] = flat
        elif cond[key] != flat:
            raise Invalid(f"attribute {key}={_shown(flat)} disagrees with conditions {key}={_shown(cond[key])}")
    known = {k: cond[k] for k in _FLAT_CONDITION_KEYS if cond.get(k) is not None}
    try:
        Conditions(**known)
    except ConfigError as exc:
        raise Invalid(f"conditions: {exc}") from None
    return cond


def devices(f: h5py.File) -> dict:
    """``/devices``: one JSON object per stream."""
    if "devices" not in f:
        return {}
    attrs = f["devices"].attrs
    return {k: json_attr(attrs, k, "/devices", dict, {}) for k in attrs}


#: The names of a channel's (scale, offset) attributes in each format version: CF's since version 2.
SCALE_ATTRS = {1: ("scale", "offset"), 2: ("scale_factor", "add_offset")}


def channel(name: str, ds: h5py.Dataset, version: int = FORMAT_VERSION) -> ChannelSpec:
    """``/channels/<name>``: 1-D integer raw counts with units, physical name and a finite, non-zero scale
    (``scale_factor`` / ``add_offset`` in format version 2, ``scale`` / ``offset`` in version 1)."""
    where = f"/channels/{name}"
    if not isinstance(ds, h5py.Dataset) or ds.ndim != 1:
        raise Invalid(f"{where} must be a 1-D dataset, got {getattr(ds, 'shape', 'a group')}")
    if ds.dtype.kind not in "iu":
        raise Invalid(f"{where} must hold integer raw counts, got {ds.dtype}")
    a = ds.attrs
    scale_key, offset_key = SCALE_ATTRS[min(max(version, 1), FORMAT_VERSION)]
    for key in ("units", "physical_name", scale_key, offset_key):
        if key not in a:
            raise Invalid(f"{where} has no attribute {key!r}")
    scale, offset = a[scale_key], a[offset_key]
    if not _is_real(scale) or float(scale) == 0.0:
        raise Invalid(f"{where} attribute {scale_key!r} must be a finite, non-zero number, got {_shown(scale)}")
    if not _is_real(offset):
        raise Invalid(f"{where} attribute {offset_key!r} must be a finite number, got {_shown(offset)}")
    return ChannelSpec(name=name, physical_name=text_attr(a, "physical_name", where), units=text_attr(a, "units", where),
                       scale=float(scale), offset=float(offset), raw_dtype=ds.dtype.name,
                       sensor=text_attr(a, "sensor", where),
                       calibration=json_attr(a, "calibration", where, dict, {}))


def time_scale(grp: h5py.Group, version: int) -> str | None:
    """The name of the ``/channels/time`` dimension scale (format version 2, where it must be one), or None
    (version 1: a dataset of that name would be a channel)."""
    if version < 2:
        return None
    where = f"/channels/{TIME_SCALE}"
    ds = grp.get(TIME_SCALE)
    if ds is None:
        raise Invalid(f"{where} is missing (format version {version} has a time dimension scale)")
    if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or ds.dtype.kind not in "iu":
        raise Invalid(f"{where} must be 1-D integer sample indices, got {getattr(ds, 'shape', 'a group')} "
                      f"{getattr(ds, 'dtype', '')}".rstrip())
    if not h5py.h5ds.is_scale(ds.id):
        raise Invalid(f"{where} is not a dimension scale")
    return TIME_SCALE


def time_values(grp: h5py.Group, channels: dict[str, h5py.Dataset], n: int, sample_period_ns: int,
                closed: bool) -> None:
    """``/channels/time`` decodes to ``i * sample_period_s`` (what netCDF tools show as the time coordinate,
    and ``dataframe()``'s ``t_s``): ``units`` s, ``scale_factor`` the sample period, ``add_offset`` 0,
    attached to every channel; in a closed session as long as the channels, from 0 to n - 1."""
    where = f"/channels/{TIME_SCALE}"
    t = grp[TIME_SCALE]
    a = t.attrs
    if text_attr(a, "units", where) != "s":
        raise Invalid(f"{where} attribute 'units' must be 's', got {_shown(a.get('units'))}")
    scale, offset = a.get("scale_factor"), a.get("add_offset", 0.0)
    period_s = sample_period_ns / 1e9
    if not _is_real(scale) or not math.isclose(float(scale), period_s, rel_tol=1e-12):
        raise Invalid(f"{where} attribute 'scale_factor' must be the sample period {period_s!r} s, got {_shown(scale)}")
    if not _is_real(offset) or float(offset) != 0.0:
        raise Invalid(f"{where} attribute 'add_offset' must be 0, got {_shown(offset)}")
    for name, ds in channels.items():
        if not h5py.h5ds.is_attached(ds.id, t.id, 0):
            raise Invalid(f"/channels/{name} is not attached to the {where} dimension scale")
    if not closed or n == 0:
        return
    if t.shape[0] != n:
        raise Invalid(f"{where} holds {t.shape[0]} samples but the channels {n}")
    first, last = int(t[0]), int(t[n - 1])  # (two chunks read: the whole ramp would cost a long session's open)
    if first != 0 or last != n - 1:
        raise Invalid(f"{where} must run from 0 to {n - 1}, got {first} .. {last}")


def lengths(datasets: dict[str, h5py.Dataset], attrs: h5py.AttributeManager, closed: bool) -> None:
    """A closed session: all channels equally long, and as long as its ``n_samples`` says."""
    if not datasets:
        raise Invalid("/channels holds no channel")
    if not closed:
        return  # (a live writer grows them one after the other)
    sizes = {name: ds.shape[0] for name, ds in datasets.items()}
    if len(set(sizes.values())) > 1:
        raise Invalid(f"channels of unequal length {sizes}")
    n = next(iter(sizes.values()))
    if "n_samples" in attrs and int(attrs["n_samples"]) != n:
        raise Invalid(f"channels hold {n} samples but n_samples says {int(attrs['n_samples'])}")


def gaps(ds: h5py.Dataset | None, n: int, closed: bool) -> None:
    """``/gaps``: (k, 2) integer rows (first, count), count >= 1, in order, not overlapping, inside the session."""
    if ds is None:
        return
    if not isinstance(ds, h5py.Dataset) or ds.ndim != 2 or ds.shape[1] != 2 or ds.dtype.kind not in "iu":
        raise Invalid(f"/gaps must be (k, 2) integer rows of (first sample, count), got "
                      f"{getattr(ds, 'shape', 'a group')} {getattr(ds, 'dtype', '')}".rstrip())
    rows = ds[()].astype(np.int64)
    if not len(rows):
        return
    first, count = rows[:, 0], rows[:, 1]
    if (first < 0).any() or (count < 1).any():
        raise Invalid("/gaps has a row with a negative first sample or a count below 1")
    if (first[1:] < first[:-1] + count[:-1]).any():
        raise Invalid("/gaps rows overlap or are out of order")
    if closed and first[-1] + count[-1] > n:
        raise Invalid(f"/gaps reaches sample {int(first[-1] + count[-1])}, past the session's {n} samples")


def events(group: dict[str, h5py.Dataset], n: int, closed: bool) -> None:
    """``/events/<name>``: 1-D integer sample indices, non-decreasing, inside the session."""
    for name, ds in group.items():
        where = f"/events/{name}"
        if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or ds.dtype.kind not in "iu":
            raise Invalid(f"{where} must be 1-D integer sample indices, got {getattr(ds, 'shape', 'a group')}")
        idx = ds[()]
        if not idx.size:
            continue
        if (np.diff(idx.astype(np.int64)) < 0).any():
            raise Invalid(f"{where} is not in increasing order")
        if idx.min() < 0 or (closed and idx.max() >= n):
            raise Invalid(f"{where} holds sample indices outside 0..{n - 1}")
