"""MATLAB ``.mat`` -> :class:`Source`: formats 4 and 5 (``-v4``, ``-v6``, ``-v7``) with ``scipy.io.loadmat``,
format 7.3 (HDF5) with h5py.

A channel is a numeric variable: a vector (``accel``), a column of a matrix (``data(:,2)`` is ``data[2]``,
1-based), or a struct field (``rec.accel``). The rate comes from ``--time NAME`` (a time vector), a
variable ``t_s`` / ``t`` / ``time``, or a scalar ``sample_period_s`` / ``dt`` / ``fs`` / ``Fs`` /
``sample_rate``; units from a struct ``units`` (``units.accel = 'g'``, as ``labrig export --mat`` writes)
or the map. Scalars, strings and other variables are kept as metadata. Limits: v7.3 files — numeric
arrays and structs of them only (no cell arrays, objects or sparse matrices); the whole file is read into
memory.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from labrig.errors import ImportFileError

from .core import Source

_TIME = ("t_s", "t", "time")
_PERIOD = ("sample_period_s", "dt", "Ts")
_RATE = ("fs", "Fs", "sample_rate", "sample_rate_Hz")
_REF = re.compile(r"^(?P<var>[^\[\(]+?)\s*(?:\[(?P<a>\d+)\]|\(\s*:\s*,\s*(?P<b>\d+)\s*\))$")


def _load_v5(path: Path) -> dict:
    from scipy.io import loadmat

    try:
        return {k: v for k, v in loadmat(path, simplify_cells=True).items() if not k.startswith("__")}
    except NotImplementedError:
        return _load_v73(path)
    except (OSError, ValueError, TypeError) as exc:
        raise ImportFileError(f"{path}: not a readable MAT file ({' '.join(str(exc).split())})") from None


def _load_v73(path: Path) -> dict:
    import h5py

    def walk(obj):
        if isinstance(obj, h5py.Dataset):
            cls = obj.attrs.get("MATLAB_class", b"")
            cls = cls.decode() if isinstance(cls, bytes) else str(cls)
            if obj.dtype.kind not in "iuf" or cls in ("cell", "char") or "MATLAB_sparse" in obj.attrs:
                return f"<{cls or obj.dtype} not read>"
            arr = obj[()].T  # MATLAB is column-major: h5py sees the transpose
            return arr.item() if arr.size == 1 else np.squeeze(arr)
        return {k: walk(v) for k, v in obj.items() if not k.startswith("#")}

    try:
        with h5py.File(path, "r") as f:
            return walk(f)
    except OSError as exc:
        raise ImportFileError(f"{path}: not a readable MAT file ({' '.join(str(exc).split())})") from None


def _numeric_vector(v) -> bool:
    return isinstance(v, np.ndarray) and v.dtype.kind in "iuf" and v.ndim == 1 and v.size > 1


def read_mat(path: str | Path, *, time_column: str | None = None) -> Source:
    """Read a MAT file (see the module docstring) into a :class:`Source`."""
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(128)
    data = _load_v73(path) if head[:8] == b"\x89HDF\r\n\x1a\n" or b"MATLAB 7.3" in head else _load_v5(path)
    columns, meta = {}, {}

    def add(prefix: str, obj) -> None:
        for k, v in obj.items():
            name = f"{prefix}{k}"
            if isinstance(v, dict):
                if name == "units":
                    meta["units"] = {kk: str(vv) for kk, vv in v.items()}
                else:
                    add(name + ".", v)
            elif isinstance(v, np.ndarray) and v.dtype.kind in "iuf" and v.ndim == 2 and min(v.shape) == 1:
                columns[name] = np.asarray(v.ravel(), dtype=np.float64)
            elif _numeric_vector(v):
                columns[name] = np.asarray(v, dtype=np.float64)
            elif isinstance(v, np.ndarray) and v.dtype.kind in "iuf" and v.ndim == 2:
                for j in range(v.shape[1]):
                    columns[f"{name}[{j + 1}]"] = np.asarray(v[:, j], dtype=np.float64)
                meta.setdefault("matrices", {})[name] = list(v.shape)
            elif isinstance(v, (int, float, str, np.generic)):
                meta[name] = v.item() if isinstance(v, np.generic) else v
            elif isinstance(v, np.ndarray) and v.size <= 64:
                meta[name] = v.tolist()
            else:
                meta[name] = f"<{type(v).__name__} not read>"

    add("", data)
    aliases = {}
    for name in list(columns):
        m = _REF.match(name)
        if m:
            aliases[f"{m['var']}(:,{m['a']})"] = name
    time_s = None
    tname = time_column if time_column is not None else next((t for t in _TIME if t in columns), None)
    if tname is not None:
        tname = aliases.get(tname, tname)
        if tname not in columns:
            raise ImportFileError(f"{path}: no time variable {tname!r} (it has {', '.join(map(repr, columns))})")
        time_s = columns.pop(tname)
        meta["time_variable"] = tname
    period = None
    if time_s is None:
        for k in _PERIOD:
            if isinstance(meta.get(k), (int, float)) and meta[k] > 0:
                period = float(meta[k])
        for k in _RATE:
            if period is None and isinstance(meta.get(k), (int, float)) and meta[k] > 0:
                period = 1.0 / float(meta[k])
    # a labrig export: sample_period_s is exact, so prefer it to the printed time column
    if "labrig_session" in meta and isinstance(meta.get("sample_period_s"), float):
        period, time_s = float(meta["sample_period_s"]), None
    units = dict(meta.pop("units", {}))
    calibration, conditions = {}, {}
    if isinstance(meta.get("labrig_session"), str):  # a labrig export: its calibration and conditions
        import json

        try:
            info = json.loads(meta["labrig_session"])
            calibration = {k: v for k, v in (info.get("calibration") or {}).items() if isinstance(v, dict)}
            conditions = {k: v for k, v in (info.get("conditions") or {}).items()
                          if k in ("speed_rpm", "clearance_mm", "coupler") and v is not None}
        except ValueError:
            pass
    meta = {k: (v if isinstance(v, (int, float, str, list, dict)) or v is None else str(v)) for k, v in meta.items()}
    return Source(path=path, format="mat", columns=columns, units=units, sample_period_s=period, time_s=time_s,
                  metadata=meta, aliases=aliases, calibration=calibration, conditions=conditions)
