"""labrig's one JSON encoding, for the CLI's ``--json`` output, session attributes and analysis summaries.

Rules: numpy scalars and arrays become numbers and lists, paths become text, pandas tables become
``{column: [values]}``, and a float that is not finite (NaN, ±inf) becomes ``null`` — JSON has no NaN, and
strict parsers (browsers, ``jq``) refuse Python's ``NaN`` extension. Output never contains ``NaN``.

>>> import numpy as np
>>> dumps({"peak": np.float64(1.5), "missing": float("nan"), "angles": np.arange(2)})
'{"angles": [0, 1], "missing": null, "peak": 1.5}'
"""
from __future__ import annotations

import json
import math
from pathlib import PurePath
from typing import Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """``obj`` with every value made JSON-able by the rules of this module (a new object; ``obj`` unchanged)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, PurePath):
        return str(obj)
    if hasattr(obj, "to_dict") and hasattr(obj, "columns"):  # a pandas DataFrame
        return to_jsonable(obj.to_dict(orient="list"))
    return obj


def dumps(obj: Any, **kw: Any) -> str:
    """``json.dumps`` of :func:`to_jsonable` (keys sorted unless ``sort_keys=False``); TypeError for an object
    that has no JSON form."""
    kw.setdefault("sort_keys", True)
    return json.dumps(to_jsonable(obj), allow_nan=False, **kw)
