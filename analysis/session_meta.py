"""What a session is and who made it, for people: its kind (recording, simulated recording, model session),
operator, notes and creation time — shown the same way by ``labrig info``, the report and the campaign table."""
from __future__ import annotations

from pathlib import Path
from typing import Any

#: transport URL of a session written by ``labrig model simulate`` (:mod:`labrig.model_session`)
MODEL_URL = "model://labrig"

#: label of each session kind
KIND_LABELS = {"model": "model session (labrig model simulate)", "simulated": "simulated recording",
               "recorded": "recording"}

#: how a one-line summary marks each kind (a recording needs no mark)
SHORT_KIND_LABELS = {"model": " (model session)", "simulated": " (simulated)", "recorded": ""}


def session_kind(info: dict[str, Any]) -> str:
    """``"model"``, ``"simulated"`` or ``"recorded"`` from a session's ``info()`` dict.

    >>> session_kind({"simulated": True, "transport_urls": ["model://labrig"]})
    'model'
    >>> session_kind({"simulated": True, "transport_urls": ["sim://rig?speed=277"]})
    'simulated'
    >>> session_kind({"simulated": False, "transport_urls": ["/dev/ttyUSB0"]})
    'recorded'
    """
    if MODEL_URL in (info.get("transport_urls") or []):
        return "model"
    return "simulated" if info.get("simulated") else "recorded"


def session_meta(path: str | Path) -> dict[str, Any]:
    """``{kind, kind_label, operator, notes, created_utc}`` of the session file ``path`` (values None when not stored)."""
    from labrig.session import open_session

    with open_session(path) as session:
        info = session.info()
    kind = session_kind(info)
    return {"kind": kind, "kind_label": KIND_LABELS[kind], "operator": info.get("operator") or None,
            "notes": info.get("notes") or None, "created_utc": info.get("created_utc") or None}


__all__ = ["KIND_LABELS", "SHORT_KIND_LABELS", "MODEL_URL", "session_kind", "session_meta"]
