"""Export a session in physical units: CSV (chunk by chunk), MATLAB ``.mat`` and Parquet.

Every export has the columns of :meth:`labrig.session.SessionReader.dataframe`: ``t_s`` (s, full float64
resolution), one column per channel in physical units and, with a ``strain_bridge`` channel,
``strain_microstrain`` (µε, from the recorded bridge constants). Gap samples are empty fields (CSV) or
NaN (MAT, Parquet). A target that exists is refused unless ``force``; the file is written under a temporary
name beside the target and renamed at the end, so a failed export leaves nothing half-written.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from labrig._json import dumps
from labrig.errors import SessionError, UsageError
from labrig.session import SessionReader, open_session

#: Samples per chunk of the streamed exports (CSV, Parquet): bounded memory for long sessions.
CHUNK_SAMPLES = 1 << 18


@contextlib.contextmanager
def _atomic_target(out: Path, suffixes: tuple[str, ...], force: bool) -> Iterator[Path]:
    """A temporary path beside ``out`` to write to; renamed to ``out`` when the block succeeds, removed if not."""
    if out.suffix.lower() not in suffixes:
        raise UsageError(f"export target {out} should end in {' or '.join(suffixes)}")
    if out.exists() and not force:
        raise UsageError(f"{out} exists: choose another name or add --force to overwrite it")
    if out.is_dir():
        raise UsageError(f"{out} is a directory: give a file name")
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    try:
        yield tmp
        os.replace(tmp, out)
    except OSError as exc:
        raise SessionError(f"cannot write {out}: {exc.strerror or exc}; check the folder and free space") from None
    finally:
        tmp.unlink(missing_ok=True)


def _channel_names(s: SessionReader, session_path: str | Path, channels: Sequence[str] | None) -> list[str]:
    names = list(channels) if channels else list(s.channels)
    unknown = [n for n in names if n not in s.channels]
    if unknown:
        raise UsageError(f"{session_path}: no channel(s) {unknown}; it has {sorted(s.channels)}")
    return names


def _chunks(s: SessionReader, names: list[str], chunk_samples: int):
    for start in range(0, s.n_samples, chunk_samples):
        yield s.dataframe(names, start, min(start + chunk_samples, s.n_samples), mask_gaps=True)


def export_csv(session_path: str | Path, out: str | Path, *, channels: Sequence[str] | None = None,
               chunk_samples: int = CHUNK_SAMPLES, force: bool = False) -> int:
    """Write ``t_s`` and one column per channel (physical units in the header, e.g. ``accel_m_s2 [m/s^2]``).

    Numbers are written in the shortest form that reads back as the same float64 (Python's ``repr``), so
    the export is lossless and every ``t_s`` of a long session stays distinct. Returns the number of rows.
    Gap samples are written as empty fields.
    """
    out = Path(out)
    with open_session(session_path) as s:
        names = _channel_names(s, session_path, channels)
        rows = 0
        with _atomic_target(out, (".csv", ".tsv"), force) as tmp:
            sep = "\t" if out.suffix.lower() == ".tsv" else ","
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                for i, df in enumerate(_chunks(s, names, chunk_samples)):
                    if i == 0:
                        units = df.attrs["units"]
                        fh.write(sep.join(f"{c} [{units[c]}]" for c in df.columns) + "\n")
                    df.to_csv(fh, sep=sep, header=False, index=False, na_rep="")  # float_format None: repr
                    rows += len(df)
                if rows == 0:  # an empty session still gets its header
                    df = s.dataframe(names, 0, 0)
                    fh.write(sep.join(f"{c} [{df.attrs['units'][c]}]" for c in df.columns) + "\n")
    return rows


def _metadata(s: SessionReader) -> dict:
    """The session's description for the exports' metadata (JSON-able)."""
    info = s.info()
    info["calibration"] = {n: c.calibration for n, c in s.channels.items()}
    return info


def export_mat(session_path: str | Path, out: str | Path, *, channels: Sequence[str] | None = None,
               force: bool = False) -> int:
    """Write a MATLAB ``.mat`` file (format 5, ``scipy.io.savemat``; loads with ``load`` in MATLAB/Octave).

    Variables: one double column vector per column of :meth:`SessionReader.dataframe` (``t_s``,
    ``accel_m_s2``, ..., ``strain_microstrain``), ``units`` (struct: column -> units), ``sample_period_s``,
    ``crank_index`` (int64 sample indices, 0-based), ``gaps`` (k x 2 int64 rows of first sample, count),
    ``conditions`` (struct) and ``labrig_session`` (the session's description, JSON text, with the
    calibration of every channel). The whole session is held in memory (MAT files are written at once):
    about 8 bytes per sample and column. Returns the number of rows.
    """
    from scipy.io import savemat

    out = Path(out)
    with open_session(session_path) as s:
        names = _channel_names(s, session_path, channels)
        df = s.dataframe(names, mask_gaps=True)
        if len(df.columns) > 1 and 8 * len(df) * len(df.columns) >= 2**31:
            raise UsageError(f"{session_path}: {len(df)} samples are too many for one MAT variable (2 GiB); "
                             "export to --csv or --parquet, or fewer --channel")
        variables: dict = {c: df[c].to_numpy()[:, None] for c in df.columns}
        variables["units"] = dict(df.attrs["units"])
        variables["sample_period_s"] = float(s.sample_period_s)
        variables["crank_index"] = (s.events("crank_index") if "crank_index" in s.event_names
                                    else np.zeros(0, dtype=np.int64))[:, None]
        variables["gaps"] = s.gaps
        variables["conditions"] = {k: v for k, v in s.conditions.items() if v is not None}
        variables["labrig_session"] = dumps(_metadata(s), sort_keys=True)
        with _atomic_target(out, (".mat",), force) as tmp:
            with open(tmp, "wb") as fh:
                savemat(fh, variables, do_compression=False, oned_as="column")
    return len(df)


def export_parquet(session_path: str | Path, out: str | Path, *, channels: Sequence[str] | None = None,
                   chunk_samples: int = CHUNK_SAMPLES, force: bool = False) -> int:
    """Write an Apache Parquet file (pyarrow, the optional ``parquet`` extra), chunk by chunk.

    Columns as :meth:`SessionReader.dataframe` (float64); units and the session's description are in the
    schema metadata (``labrig_units``, ``labrig_session``, JSON). Returns the number of rows.
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise UsageError("--parquet needs pyarrow, which is not installed: pip install 'labrig[parquet]'") from None
    out = Path(out)
    with open_session(session_path) as s:
        names = _channel_names(s, session_path, channels)
        rows = 0
        meta = {"labrig_session": dumps(_metadata(s), sort_keys=True)}
        with _atomic_target(out, (".parquet",), force) as tmp:
            writer = None
            try:
                for df in _chunks(s, names, chunk_samples):
                    table = pa.Table.from_pandas(df, preserve_index=False)
                    if writer is None:
                        meta["labrig_units"] = dumps(df.attrs["units"])
                        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
                        writer = pq.ParquetWriter(tmp, table.schema)
                    writer.write_table(table.cast(writer.schema))
                    rows += len(df)
                if writer is None:
                    df = s.dataframe(names, 0, 0)
                    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
            finally:
                if writer is not None:
                    writer.close()
    return rows
