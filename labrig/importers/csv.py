"""CSV / TSV (oscilloscope and DAQ exports, ``labrig export --csv``) -> :class:`Source`.

Layout understood::

    [preamble lines]          anything (instrument, date, "Sample Interval,1e-06"): kept as metadata
    [header]                  column names, a unit in brackets or parentheses: ``accel_m_s2 [m/s^2]``, ``CH1(V)``
    [units row]               optional (Rigol style ``Second,Volt,Volt``): used when every field is a unit
    numeric rows              one sample per row, the same number of fields in every row; an empty field is NaN

The delimiter is ``,``, tab or ``;`` (sniffed from the data rows; tab for ``.tsv``); the decimal mark is
``.``. Without a header, columns are named ``1``, ``2``, ... (1-based); with one, they can be mapped by
name or by number. The time column is ``--time NAME`` or, if its name says so (``t``, ``t_s``, ``time``,
``x``, ``second``), the first column; its unit from the header or seconds. A preamble line ``Sample
Interval`` / ``Sample Rate`` / ``XInc`` gives the rate when there is no time column.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from labrig.errors import ImportFileError

from .core import UNITS, Source

_HEAD_LINES = 400
_TIME_NAMES = ("t", "t_s", "time", "time_s", "x", "second", "seconds", "sec", "s")
_UNIT_RE = re.compile(r"^(?P<name>.*?)\s*[\[(](?P<unit>[^\])]*)[\])]\s*$")
_PERIOD_KEYS = ("sample interval", "sampling interval", "xinc", "x increment", "increment", "dt")
_RATE_KEYS = ("sample rate", "sampling rate", "sample_rate", "fs")


def _is_number(field: str) -> bool:
    try:
        float(field)
        return True
    except ValueError:
        return False


def _numeric(fields: list[str]) -> bool:
    vals = [f.strip() for f in fields]
    return any(vals) and all(not v or _is_number(v) for v in vals)


def _split_unit(text: str) -> tuple[str, str | None]:
    m = _UNIT_RE.match(text.strip())
    if m and m["name"]:
        return m["name"].strip(), m["unit"].strip()
    return text.strip(), None


def _head(path: Path) -> list[str]:
    lines = []
    try:
        with open(path, "r", encoding="utf-8-sig", errors="replace", newline="") as fh:
            for _ in range(_HEAD_LINES):
                line = fh.readline()
                if not line:
                    break
                lines.append(line.rstrip("\r\n"))
    except OSError as exc:
        raise ImportFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return lines


def _delimiter(path: Path, lines: list[str]) -> str:
    if path.suffix.lower() == ".tsv":
        return "\t"
    tail = [ln for ln in lines[-20:] if ln.strip()]
    best, fields = None, 1
    for d in ("\t", ",", ";"):
        counts = {ln.count(d) for ln in tail}
        if len(counts) == 1 and (c := counts.pop()) + 1 > fields:
            best, fields = d, c + 1
    if best is None:
        return ","  # one column
    return best


def _data_start(lines: list[str], d: str, path: Path) -> int:
    """The first numeric line with the field count of most numeric lines (of the file's head)."""
    split = [ln.split(d) for ln in lines]
    numeric = [i for i, f in enumerate(split) if _numeric(f)]
    if not numeric:
        raise ImportFileError(f"{path}: no rows of numbers found in the first {len(lines)} lines; is it a CSV/TSV "
                              "export with one sample per row (decimal point '.')?")
    counts = [len(split[i]) for i in numeric]
    mode = max(set(counts), key=counts.count)
    return next(i for i in numeric if len(split[i]) == mode)


def _ragged(path: Path, d: str, start_line: int, ncols: int) -> None:
    """Check that every data line has ``ncols`` fields (blockwise, vectorised); ImportFileError on the first that
    does not, naming its line. Blank lines may only end the file."""
    delim = ord(d)

    def blank_line(line: int) -> ImportFileError:
        return ImportFileError(f"{path}: line {line + 1} is empty; remove it (a gap is a row of empty fields)")

    with open(path, "rb") as fh:
        for _ in range(start_line):
            fh.readline()
        line_no = start_line  # 0-based line index of the block's first line
        rest = b""
        first_blank: int | None = None  # the first blank line so far (only more blank lines may follow it)
        while True:
            chunk = fh.read(1 << 24)
            buf = rest + chunk
            if not chunk and buf and not buf.endswith(b"\n"):
                buf += b"\n"
            last = buf.rfind(b"\n") + 1
            body, rest = buf[:last], buf[last:]
            if body:
                a = np.frombuffer(body, dtype=np.uint8)
                nl = np.flatnonzero(a == 10)
                starts = np.concatenate(([0], nl[:-1] + 1))
                # delimiters per line: where each newline falls among the delimiters' positions (a cumulative
                # sum over every byte cost 3x more: 8 bytes written per byte read)
                ends = np.searchsorted(np.flatnonzero(a == delim), nl)
                fields = np.diff(ends, prepend=0) + 1
                blank = nl - starts - (a[np.maximum(nl - 1, 0)] == 13) <= 0
                filled = np.flatnonzero(~blank)
                if first_blank is not None and filled.size:
                    raise blank_line(first_blank)
                bad = np.flatnonzero((fields != ncols) & ~blank)
                blanks = np.flatnonzero(blank)
                if blanks.size and filled.size and blanks[0] < filled[-1]:
                    if not bad.size or blanks[0] < bad[0]:
                        raise blank_line(line_no + int(blanks[0]))
                if bad.size:
                    k = int(bad[0])
                    raise ImportFileError(f"{path}: line {line_no + k + 1} has {int(fields[k])} fields, the header and "
                                          f"the rows before it {ncols} (a ragged row); fix or remove that line")
                if blanks.size and first_blank is None:
                    first_blank = line_no + int(blanks[0])
                line_no += nl.size
            if not chunk:
                break


def _bad_cell(path: Path, d: str, skip: int, ncols: int, names: list[str]) -> ImportFileError:
    """Locate the first cell that is not a number (the slow path, only after the fast parse failed)."""
    import pandas as pd

    raw = pd.read_csv(path, sep=d, header=None, skiprows=skip, dtype=str, keep_default_na=False,
                      skip_blank_lines=True, names=list(range(ncols)), engine="c", encoding="utf-8-sig")
    for j in range(ncols):
        col = raw[j].str.strip()
        num = pd.to_numeric(col, errors="coerce")
        bad = num.isna() & (col != "") & ~col.str.lower().isin(("nan", "-nan", "+nan"))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            return ImportFileError(f"{path}: line {skip + i + 1}, column {names[j]!r}: {raw[j].iloc[i]!r} is not a "
                                   "number; fix the cell (decimal point '.') or leave it empty")
    return ImportFileError(f"{path}: a cell after line {skip} is not a number; check the file")


def read_csv(path: str | Path, *, time_column: str | None = None, delimiter: str | None = None) -> Source:
    """Read a CSV/TSV file (see the module docstring) into a :class:`Source`.

    Raises
    ------
    ImportFileError
        Unreadable file, no numeric rows, a ragged row, a cell that is not a number — naming the line.
    """
    import pandas as pd

    path = Path(path)
    lines = _head(path)
    if not any(ln.strip() for ln in lines):
        raise ImportFileError(f"{path}: the file is empty")
    d = delimiter or _delimiter(path, lines)
    start = _data_start(lines, d, path)
    ncols = len(lines[start].split(d))
    before = [i for i in range(start) if lines[i].strip()]
    header = units_row = None
    if before and len(lines[before[-1]].split(d)) == ncols:
        header = before[-1]
        cand = [f.strip() for f in lines[header].split(d)]
        if len(before) > 1 and len(lines[before[-2]].split(d)) == ncols and all(c.replace(" ", "") in UNITS or c in ("Volt", "Second", "Amp", "Ampere", "Volts") for c in cand):
            units_row, header = header, before[-2]
    names, units = [], {}
    if header is not None:
        for j, f in enumerate(lines[header].split(d)):
            name, unit = _split_unit(f)
            name = name or str(j + 1)
            if name in names:
                name = f"{name}_{j + 1}"
            names.append(name)
            if unit is not None:
                units[name] = unit
        if units_row is not None:
            long = {"Volt": "V", "Volts": "V", "Second": "s", "Amp": "A", "Ampere": "A"}
            for name, u in zip(names, lines[units_row].split(d)):
                units.setdefault(name, long.get(u.strip(), u.strip()))
    else:
        names = [str(j + 1) for j in range(ncols)]
    preamble = [lines[i] for i in before if i not in (header, units_row)]
    meta: dict = {"delimiter": d, "header_line": None if header is None else header + 1,
                  "first_data_line": start + 1, "preamble": preamble}
    kv = {}
    for ln in preamble:
        parts = [p.strip() for p in ln.split(d) if p.strip()]
        if len(parts) >= 2:
            kv[parts[0]] = parts[1] if len(parts) == 2 else parts[1:]
    meta["preamble_fields"] = kv

    _ragged(path, d, start, ncols)
    try:
        df = pd.read_csv(path, sep=d, header=None, skiprows=start, names=list(range(ncols)), dtype=np.float64,
                         engine="c", skip_blank_lines=True, encoding="utf-8-sig", na_values=[""],
                         keep_default_na=False)
    except (ValueError, TypeError):
        raise _bad_cell(path, d, start, ncols, names) from None
    except OSError as exc:
        raise ImportFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    columns = {name: df[j].to_numpy(dtype=np.float64) for j, name in enumerate(names)}
    aliases = {str(j + 1): name for j, name in enumerate(names)}

    time_name = None
    if time_column is not None:
        col = aliases.get(time_column, time_column)
        if col not in columns:
            raise ImportFileError(f"{path}: no time column {time_column!r} (it has {', '.join(map(repr, names))})")
        time_name = col
    elif header is not None and names[0].lower() in _TIME_NAMES:
        time_name = names[0]
    time_s = None
    if time_name is not None:
        from .core import convert_unit

        factor = convert_unit(units.get(time_name, "s"), "s", f"{path}: time column {time_name!r}")
        time_s = columns.pop(time_name) * factor
        meta["time_column"] = time_name
    period = None
    if time_s is None:
        for key, value in kv.items():
            k = key.lower().strip(": ")
            v = value if isinstance(value, str) else value[0]
            if _is_number(v) and float(v) > 0:
                if k in _PERIOD_KEYS:
                    period = float(v)
                elif k in _RATE_KEYS:
                    period = 1.0 / float(v)
    return Source(path=path, format="csv", columns=columns, units=units, sample_period_s=period, time_s=time_s,
                  metadata=meta, aliases=aliases, row_offset=start)
