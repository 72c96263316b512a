"""Export a session to CSV in physical units, chunk by chunk (memory bounded for long sessions)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from typing import Sequence

from labrig.errors import SessionError, UsageError
from labrig.session import open_session


def export_csv(session_path: str | Path, out: str | Path, *, channels: Sequence[str] | None = None,
               chunk_samples: int = 1 << 18) -> int:
    """Write ``t_s`` and one column per channel (physical units in the header, e.g. ``accel [m/s^2]``).

    Returns the number of rows written. Gap samples are written as empty fields.
    """
    out = Path(out)
    if out.suffix.lower() != ".csv":
        raise UsageError(f"export target {out} should end in .csv")
    with open_session(session_path) as s:
        names = list(channels) if channels else list(s.channels)
        unknown = set(names) - set(s.channels)
        if unknown:
            raise UsageError(f"{session_path}: no channel(s) {sorted(unknown)}; it has {sorted(s.channels)}")
        rows = 0
        try:
            with open(out, "w", encoding="utf-8", newline="") as fh:
                header = ["t_s [s]"] + [f"{s.channels[n].physical_name} [{s.channels[n].units}]" for n in names]
                fh.write(",".join(header) + "\n")
                for start in range(0, s.n_samples, chunk_samples):
                    stop = min(start + chunk_samples, s.n_samples)
                    data = s.read(names, start, stop, mask_gaps=True)  # gaps become empty fields, not zeros
                    df = pd.DataFrame({"t_s": np.arange(start, stop) * s.sample_period_s, **data})
                    df.to_csv(fh, header=False, index=False, float_format="%.6g", na_rep="")
                    rows += stop - start
        except OSError as exc:
            raise SessionError(f"cannot write {out}: {exc.strerror}; check the folder and free space") from None
    return rows
