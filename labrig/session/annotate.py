"""Correct a finished session's metadata: conditions, operator, notes (``labrig annotate``).

Only root attributes change (``conditions`` and its flat copies, the ``rig`` description's matching
entries, ``operator``, ``notes``); the raw data, events, gaps and truth are not touched. Every change is
appended, with its UTC time and the old and new values, to the JSON list attribute ``annotations``.
"""
from __future__ import annotations

import os
from typing import Any

import h5py

import labrig
from labrig.errors import SessionError, UsageError
from labrig.rig import CONDITION_FIELDS, Conditions

from .format import _FLAT_CONDITION_KEYS, _attr_value, _dumps, _load_json_attr, _utc_now_iso, journal_path, lock_path
from .reader import open_session

#: rig-description entries that repeat a condition (kept in step with it)
_RIG_KEYS = {"speed_rpm": "nominal_speed_rpm", "clearance_mm": "clearance_mm", "coupler": "coupler"}


def annotate_session(path: str | os.PathLike, *, conditions: dict[str, Any] | None = None,
                     where: str | dict[str, str] = "annotate", operator: str | None = None,
                     notes: str | None = None) -> dict[str, list]:
    """Change a closed session's conditions (numbers or typed text), operator and notes.

    Parameters
    ----------
    path : session file (not being recorded, no journal beside it)
    conditions : ``{"speed_rpm" | "clearance_mm" | "coupler": value}``; validated by
        :class:`labrig.rig.Conditions` together with the values kept (ConfigError, exit 2, prefixed by ``where``)
    operator, notes : new text (None: unchanged)

    Returns
    -------
    dict
        ``{attribute: [old, new]}`` of what changed (empty: nothing to do; the file is then not written).

    Raises
    ------
    SessionFormatError
        Not a readable labrig session.
    UsageError
        A session still being recorded or with a journal to recover first.
    """
    path = os.fspath(path)
    for beside in (lock_path(path), journal_path(path)):
        if beside.exists():
            raise UsageError(f"{path}: {beside.name} beside it (being recorded, or to recover first with "
                             f"`labrig recover {path}`); annotate a finished session")
    with open_session(path) as s:  # checks the format (SessionFormatError)
        old_conditions = Conditions.from_record(dict(s.conditions), where=f"{path}: recorded conditions")
        old = {"operator": s.operator, "notes": s.notes}
    new_conditions = Conditions.from_text(where=where, base=old_conditions,
                                          **{k: v for k, v in (conditions or {}).items() if v is not None})
    changes: dict[str, list] = {}
    for key in CONDITION_FIELDS:
        before, after = getattr(old_conditions, key), getattr(new_conditions, key)
        if before != after:
            changes[key] = [before, after]
    for key, value in (("operator", operator), ("notes", notes)):
        if value is not None and value != old[key]:
            changes[key] = [old[key], value]
    if not changes:
        return changes
    try:
        with h5py.File(path, "r+") as f:
            a = f.attrs
            a["conditions"] = _dumps(new_conditions.as_dict())
            for key in _FLAT_CONDITION_KEYS:  # an unknown condition has no flat attribute
                value = getattr(new_conditions, key)
                if value is None:
                    if key in a:
                        del a[key]
                else:
                    a[key] = _attr_value(value)
            rig = dict(_load_json_attr(a, "rig", {}) or {})
            if rig:
                rig.update({_RIG_KEYS[k]: getattr(new_conditions, k) for k in CONDITION_FIELDS if k in changes})
                a["rig"] = _dumps(rig)
            for key in ("operator", "notes"):
                if key in changes:
                    a[key] = changes[key][1]
            history = list(_load_json_attr(a, "annotations", []) or [])
            history.append({"time_utc": _utc_now_iso(), "labrig_version": labrig.__version__, "changes": changes})
            a["annotations"] = _dumps(history)
    except OSError as exc:
        raise SessionError(f"{path}: cannot write its attributes ({exc}); is the file read-only?") from None
    return changes


__all__ = ["annotate_session"]
