"""The common core of the importers: channel map, units, the source's columns, and the session they become.

A format module reads a file into a :class:`Source` (float64 columns by name, their units if the file
says, a sample period or a time column, the file's metadata). :func:`write_session` turns it into a
labrig session through :class:`labrig.session.SessionWriter`:

* the **channel map** (``accel=CH1:g``, ``strain_bridge=3:mV*2+0.1``, ``accel=data(:,2):g``) says which source column becomes
  which session channel, in which unit, with an optional linear calibration (value in UNIT =
  column * FACTOR + OFFSET); the unit is converted to the channel's unit by :data:`UNITS`;
* **values** are stored as int32 raw counts with ``scale_factor`` / ``add_offset``: when the column's values
  lie on a uniform grid (an ADC's counts, or a labrig export) that grid is kept exactly, otherwise the
  column's range is spread over ±2**30 counts (a step of 1/2**31 of the range: below the precision of
  float32 sources);
* the **crank index**: a ``digital`` column (integer words, bit 0 the index) or an ``index`` pulse column
  (analog, thresholded half way between its extremes) gives the ``crank_index`` events, as in a recording;
* **rows** whose mapped cells are all empty (NaN) are a gap (as ``labrig export`` writes gaps); one empty
  cell among numbers is an error;
* the **sample rate** is kept when its period is a whole number of nanoseconds (within 1 ppm; sessions
  store ``sample_period_ns``), otherwise the channels are resampled to the rig clock (244 µs) with
  ``scipy.signal.resample_poly`` (a Kaiser-windowed FIR anti-alias filter) and the file says so.

The session is written under a temporary name beside the target and renamed at the end; on any error
it is removed.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from labrig.errors import ImportFileError, LabrigError, UsageError
from labrig.rig import SAMPLE_PERIOD_NS, Conditions

#: Unit -> (the unit it converts to, factor): ``value_in_target = value * factor``. Units are matched
#: case-sensitively after spaces are removed (``mV`` and ``MV`` differ); aliases map to the session's spelling.
_G = 9.80665  # standard gravity (m/s² per g), ISO 80000-3
UNITS: dict[str, tuple[str, float]] = {
    # acceleration
    "m/s^2": ("m/s^2", 1.0), "m/s²": ("m/s^2", 1.0), "m/s2": ("m/s^2", 1.0),
    "g": ("m/s^2", _G), "mg": ("m/s^2", _G * 1e-3), "mm/s^2": ("m/s^2", 1e-3),
    # voltage
    "V": ("V", 1.0), "mV": ("V", 1e-3), "uV": ("V", 1e-6), "µV": ("V", 1e-6), "kV": ("V", 1e3),
    # current
    "A": ("A", 1.0), "mA": ("A", 1e-3), "uA": ("A", 1e-6), "µA": ("A", 1e-6),
    # angular speed
    "rpm": ("rpm", 1.0), "1/min": ("rpm", 1.0), "r/min": ("rpm", 1.0), "rad/s": ("rpm", 60.0 / (2 * math.pi)),
    "Hz": ("rpm", 60.0), "rps": ("rpm", 60.0),
    # strain
    "microstrain": ("microstrain", 1.0), "µε": ("microstrain", 1.0), "ue": ("microstrain", 1.0),
    "um/m": ("microstrain", 1.0), "µm/m": ("microstrain", 1.0), "strain": ("microstrain", 1e6),
    "m/m": ("microstrain", 1e6), "mm/m": ("microstrain", 1e3),
    # dimensionless (digital words, index pulses)
    "1": ("1", 1.0), "-": ("1", 1.0), "": ("1", 1.0),
    # time (the time column)
    "s": ("s", 1.0), "ms": ("s", 1e-3), "us": ("s", 1e-6), "µs": ("s", 1e-6), "ns": ("s", 1e-9),
}

#: Session channels an import can fill: name -> (physical name, unit, sensor class name).
#: ``index`` is not stored as such: it becomes bit 0 of the ``digital`` channel.
CHANNELS: dict[str, tuple[str, str, str]] = {
    "accel": ("accel_m_s2", "m/s^2", "Accelerometer"),
    "tach": ("crank_speed_rpm", "rpm", "Tachometer"),
    "current": ("current_A", "A", "MotorCurrentSensor"),
    "strain_bridge": ("strain_bridge_V", "V", "StrainBridgeAmplifier"),
    "strain": ("strain_microstrain", "microstrain", ""),
    "digital": ("digital_bits", "1", "DigitalChannel"),
    "index": ("digital_bits", "1", "DigitalChannel"),
}

#: Half the int32 range: data spread over ±2**30 counts never reaches a rail.
_HALF_RANGE = 2**30

_NUM = r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_SPEC_RE = re.compile(rf"^(?P<unit>[^*]*?)(?:\*(?P<factor>[+-]?{_NUM}))?(?P<offset>[+-]{_NUM})?$")


def _split_column(text: str) -> tuple[str, str | None]:
    """``COLUMN[:SPEC]`` at the last ``:`` outside parentheses (``data(:,2):g`` -> ``data(:,2)``, ``g``)."""
    depth, cut = 0, None
    for i, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if ch == ":" and depth == 0:
            cut = i
    return (text, None) if cut is None else (text[:cut], text[cut + 1:])


@dataclass(frozen=True)
class ChannelMap:
    """One ``--map`` entry: session channel ``channel`` <- source ``column``, in ``unit``,
    value in ``unit`` = column * ``factor`` + ``offset``."""

    channel: str
    column: str
    unit: str | None = None
    factor: float = 1.0
    offset: float = 0.0

    @classmethod
    def parse(cls, text: str) -> "ChannelMap":
        """``CHANNEL=COLUMN[:UNIT[*FACTOR][+OFFSET]]``, e.g. ``accel=CH1:g``, ``strain_bridge=3:mV*0.5-1.2``."""
        chan, eq, rest = text.strip().partition("=")
        chan = chan.strip()
        col, spec = _split_column(rest.strip())
        m = _SPEC_RE.match(spec.strip()) if spec is not None else None
        if not eq or not col.strip() or (spec is not None and not m):
            raise UsageError(f"--map {text!r}: write CHANNEL=COLUMN[:UNIT[*FACTOR][+OFFSET]], e.g. accel=CH1:g")
        if chan not in CHANNELS:
            raise UsageError(f"--map {text!r}: unknown channel {chan!r}; map one of {', '.join(CHANNELS)}")
        unit = m["unit"].strip() if m else None
        factor = float(m["factor"]) if m and m["factor"] else 1.0
        offset = float(m["offset"]) if m and m["offset"] else 0.0
        if not (math.isfinite(factor) and factor != 0 and math.isfinite(offset)):
            raise UsageError(f"--map {text!r}: FACTOR must be finite and non-zero, OFFSET finite")
        return cls(chan, col.strip(), unit, factor, offset)


@dataclass
class Source:
    """What a format module read.

    Attributes
    ----------
    path : the file
    format : ``"csv"``, ``"tdms"``, ``"mat"``, ``"wav"``
    columns : name -> float64 1-D array (NaN: an empty cell)
    units : name -> the unit the file gives (if any)
    sample_period_s : the file's sample period (s), or None when only a time column gives it
    time_s : the time column (s), or None
    metadata : the file's own metadata (JSON-able)
    aliases : other names a column may be mapped by (e.g. a 1-based column number) -> name
    row_offset : file line number of the first data row minus one (for messages), or None
    calibration : channel -> calibration the file records (a labrig export's), used unless overridden
    conditions : test conditions the file records (a labrig export's), used unless given
    """

    path: Path
    format: str
    columns: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    sample_period_s: float | None = None
    time_s: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    aliases: dict[str, str] = field(default_factory=dict)
    row_offset: int | None = None
    calibration: dict[str, dict] = field(default_factory=dict)
    conditions: dict = field(default_factory=dict)

    def fail(self, what: str) -> ImportFileError:
        return ImportFileError(f"{self.path}: {what}")

    def where(self, i: int) -> str:
        """Name sample ``i``: the file's line (text formats) or the sample number."""
        return f"line {self.row_offset + i + 1}" if self.row_offset is not None else f"sample {i}"

    def column(self, ref: str) -> str:
        """The column a map entry names (its name, or an alias such as a column number)."""
        if ref in self.columns:
            return ref
        if ref in self.aliases:
            return self.aliases[ref]
        low = {k.lower(): k for k in self.columns}
        if ref.lower() in low:
            return low[ref.lower()]
        raise self.fail(f"no column {ref!r} (it has {', '.join(map(repr, self.columns)) or 'none'}); "
                        "fix the --map entry")


def convert_unit(unit: str, target: str, where: str) -> float:
    """Factor from ``unit`` to ``target`` (ImportFileError naming ``where`` for an unknown or wrong unit)."""
    key = unit.replace(" ", "")
    if key not in UNITS:
        raise ImportFileError(f"{where}: unknown unit {unit!r}; use one of "
                              f"{', '.join(sorted(u for u, (t, _) in UNITS.items() if t == target and u))}")
    to, factor = UNITS[key]
    if to != target:
        raise ImportFileError(f"{where}: unit {unit!r} is not a unit of {target!r}; use one of "
                              f"{', '.join(sorted(u for u, (t, _) in UNITS.items() if t == target and u))}")
    return factor


def quantise(x: np.ndarray) -> tuple[np.ndarray, float, float, str]:
    """Physical float64 values (NaN allowed: stored as 0, a gap) -> (int32 counts, scale, offset, how).

    ``how`` is ``"grid"`` when the finite values lie on a uniform grid (kept exactly: step = scale), or
    ``"range"`` when the range was spread over ±2**30 counts.
    """
    finite = x[np.isfinite(x)]
    if finite.size == 0:
        return np.zeros(x.size, dtype=np.int32), 1.0, 0.0, "empty"
    lo, hi = float(finite.min()), float(finite.max())
    if hi == lo:
        return np.zeros(x.size, dtype=np.int32), 1.0, lo, "constant"
    levels = None
    probe = np.unique(finite[: 1 << 20])
    step = float(np.min(np.diff(probe))) if probe.size > 1 else 0.0
    if step > 0 and (hi - lo) / step < 2 * _HALF_RANGE - 2:
        n = round((hi - lo) / step)
        step = (hi - lo) / n
        k = (finite - lo) / step
        if float(np.max(np.abs(k - np.rint(k)))) < 1e-3:
            levels = n
    if levels is not None:
        mid = levels // 2
        offset, scale, how = lo + mid * step, step, "grid"
    else:
        offset, scale, how = 0.5 * (lo + hi), (hi - lo) / (2 * _HALF_RANGE), "range"
    counts = np.zeros(x.size, dtype=np.int32)
    ok = np.isfinite(x)
    counts[ok] = np.rint((x[ok] - offset) / scale).astype(np.int32)
    return counts, float(scale), float(offset), how


def _period(source: Source, rate_hz: float | None) -> float:
    """The sample period (s): the given rate, the file's, or a uniform time column's."""
    if rate_hz is not None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise UsageError(f"--rate must be a positive sample rate in Hz, got {rate_hz!r}")
        return 1.0 / rate_hz
    if source.sample_period_s is not None:
        return float(source.sample_period_s)
    t = source.time_s
    if t is None:
        raise source.fail("no time column and no sample rate; give --time COLUMN or --rate HZ")
    if t.size < 2 or not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0]) if t.size else 0
        raise source.fail(f"{source.where(bad)}: the time column needs a number in every row (or give --rate HZ)"
                          if t.size >= 2 else "fewer than two samples: nothing to import")
    period = float(t[-1] - t[0]) / (t.size - 1)
    if not period > 0:
        raise source.fail("the time column does not increase; give the right --time COLUMN or --rate HZ")
    dev = np.abs(t - (t[0] + period * np.arange(t.size)))
    worst = int(np.argmax(dev))
    if dev[worst] > 0.5 * period:  # rounded printing of the time is fine, missing or uneven samples are not
        raise source.fail(f"{source.where(worst)}: the time column is not uniformly sampled (off by "
                          f"{dev[worst] / period:.2g} periods); labrig imports evenly sampled data — give --rate HZ "
                          "to ignore the time column")
    return period


def _resample_ratio(period_s: float) -> tuple[int, int]:
    """(up, down) with up/down = rig rate / source rate, as small integers."""
    ratio = Fraction(period_s / (SAMPLE_PERIOD_NS * 1e-9)).limit_denominator(1 << 20)
    if abs(float(ratio) * SAMPLE_PERIOD_NS * 1e-9 - period_s) > 1e-9 * period_s or ratio.numerator > 1 << 20:
        raise UsageError(f"cannot resample {1 / period_s:.9g} Hz to the rig clock with a small rational ratio; "
                         "give the exact rate with --rate HZ")
    return ratio.numerator, ratio.denominator


def _calibration(channel: str, overrides: Mapping[str, Any]) -> dict:
    """The stored calibration of an imported channel: the rig's default sensor's parameters (bridge
    constants for ``strain_bridge``), updated by ``overrides`` (a rig.toml ``[calibration.<channel>]``).
    The ADC and the derived scale/offset do not apply to imported values and are left out."""
    from labrig.drivers.sensors import default_sensors

    sensors = default_sensors()
    if channel not in sensors:
        return dict(overrides)
    try:
        sensor = sensors[channel].with_calibration(**overrides) if overrides else sensors[channel]
    except LabrigError as exc:
        raise UsageError(f"[calibration.{channel}]: {exc}") from None
    return {k: v for k, v in sensor.calibration().items() if k not in ("adc", "scale_per_count", "offset")}


def _rising_edges(bit: np.ndarray) -> np.ndarray:
    """Sample indices where a 0/1 series goes from 0 to 1 (the sample before the first counts as 0, as for
    a recording, whose first digital word follows a 0)."""
    from labrig.drivers.sensors import DigitalChannel

    return DigitalChannel().rising_edges(bit.astype(np.uint16), 0).astype(np.int64)


def write_session(source: Source, output: str | os.PathLike, maps: Sequence[ChannelMap], *,
                  rate_hz: float | None = None, conditions: Mapping[str, Any] | None = None,
                  calibration: Mapping[str, Mapping[str, Any]] | None = None, operator: str = "",
                  notes: str = "", force: bool = False, index_threshold: float | None = None) -> dict:
    """Write ``source`` as a session (see the module docstring). Returns a JSON-able summary.

    Parameters
    ----------
    source : what a format module read
    output : the new session file (must not exist unless ``force``)
    maps : channel map entries (at least one; ``accel`` is what the impact analysis needs)
    rate_hz : sample rate (Hz) overriding the file's and its time column
    conditions : ``speed_rpm``, ``clearance_mm``, ``coupler`` (validated by :class:`labrig.rig.Conditions`)
    calibration : ``{channel: {parameter: value}}`` (a rig.toml's ``[calibration]``): bridge constants etc.;
        tables of channels that are not mapped are not used
    index_threshold : level of an ``index`` pulse column (in its mapped unit) above which it is high
        [half way between its extremes]
    """
    from labrig.session import ChannelSpec, SessionWriter

    output = Path(output)
    if not maps:
        raise UsageError(f"{source.path}: no channel map; give --map CHANNEL=COLUMN[:UNIT] (e.g. --map accel=CH1:g)")
    seen: dict[str, str] = {}
    for m in maps:
        target = "digital" if m.channel == "index" else m.channel
        if target in seen:
            raise UsageError(f"--map {m.channel}: the {target} channel is mapped twice; map it once")
        seen[target] = m.channel
    cond: dict = {}
    given = {**{k: v for k, v in source.conditions.items() if v is not None},
             **{k: v for k, v in (conditions or {}).items() if v is not None}}
    if given:
        checked = Conditions.from_record(given, where="conditions" if conditions else f"{source.path}: conditions")
        cond = {k: v for k, v in checked.as_dict().items() if v is not None}
    if output.exists() and not force:
        raise UsageError(f"{output} exists: choose another name or add --force to overwrite it")
    if output.suffix.lower() not in (".h5", ".hdf5"):
        raise UsageError(f"session file {output} should end in .h5")

    mapped = {m.channel: source.column(m.column) for m in maps}
    sizes = {col: source.columns[col].size for col in mapped.values()}
    if source.time_s is not None and rate_hz is None:
        sizes["the time column"] = source.time_s.size
    n = min(sizes.values())
    if any(v != n for v in sizes.values()):
        raise source.fail("columns of different lengths (" + ", ".join(f"{k!r}: {v}" for k, v in sizes.items())
                          + " samples); every channel needs one value per sample")
    if n < 2:
        raise source.fail(f"{n} sample(s): nothing to import")
    period_s = _period(source, rate_hz)

    # --- the mapped columns, in the channels' units
    values: dict[str, np.ndarray] = {}
    how_map: dict[str, dict] = {}
    for m in maps:
        col = source.column(m.column)
        target = "digital" if m.channel == "index" else m.channel
        unit_target = CHANNELS[m.channel][1]
        unit = m.unit if m.unit is not None else source.units.get(col)
        if unit is None:
            if unit_target == "1":
                unit = "1"
            else:
                raise source.fail(f"column {col!r} has no unit; give one: --map {m.channel}={m.column}:UNIT "
                                  f"(e.g. {unit_target})")
        if m.channel == "index":  # a pulse: only its level relative to the threshold counts, in any known unit
            factor = 1.0
            if unit.replace(" ", "") not in UNITS:
                convert_unit(unit, "V", f"{source.path}: column {col!r}")  # the unknown-unit error
        else:
            factor = convert_unit(unit, unit_target, f"{source.path}: column {col!r}")
        x = np.asarray(source.columns[col], dtype=np.float64)
        if m.factor != 1.0 or m.offset != 0.0:
            x = x * m.factor + m.offset
        if factor != 1.0:
            x = x * factor
        values[target] = x
        how_map[target] = {"from": m.channel, "column": col, "unit": unit, "factor": m.factor, "offset": m.offset,
                           "unit_factor": factor}

    # --- gaps: rows whose mapped cells are all empty; one empty cell among numbers is an error
    empty = np.stack([~np.isfinite(v) for v in values.values()])
    all_empty = empty.all(axis=0)
    partial = empty.any(axis=0) & ~all_empty
    if partial.any():
        i = int(np.flatnonzero(partial)[0])
        col = [how_map[t]["column"] for t, v in values.items() if not np.isfinite(v[i])][0]
        raise source.fail(f"{source.where(i)}: no number in column {col!r} while the row has others; fill it or "
                          "leave the whole row empty (a gap)")

    # --- digital words / index pulses -> digital channel (bit 0 = crank index)
    if "digital" in values:
        x = values["digital"]
        if seen["digital"] == "index":
            fin = x[np.isfinite(x)]
            thr = index_threshold if index_threshold is not None else 0.5 * (float(fin.min()) + float(fin.max()))
            words = np.where(np.isfinite(x) & (x > thr), 1, 0).astype(np.uint16)
            how_map["digital"]["threshold"] = thr
        else:
            ok = np.isfinite(x)
            bad = ok & ((x != np.rint(x)) | (x < 0) | (x > 65535))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise source.fail(f"{source.where(i)}: the digital column {how_map['digital']['column']!r} holds "
                                  f"{x[i]!r}, not a 16-bit word; map a pulse column as index=COLUMN instead")
            words = np.where(ok, x, 0).astype(np.uint16)
        values["digital"] = words

    # --- the sample clock: keep it if the session format can, else resample to the rig clock
    period_ns = period_s * 1e9
    resampled = None
    if abs(round(period_ns) - period_ns) <= 1e-6 * period_ns and round(period_ns) >= 1:
        sample_period_ns = int(round(period_ns))
    else:
        if all_empty.any():
            raise source.fail(f"has gaps (empty rows) and a sample period of {period_ns:.6g} ns that sessions "
                              "cannot store (whole ns); labrig cannot resample across gaps: fill or cut them")
        up, down = _resample_ratio(period_s)
        values, n = _resample(values, up, down)
        all_empty = np.zeros(n, dtype=bool)
        sample_period_ns = SAMPLE_PERIOD_NS
        resampled = {"from_rate_Hz": 1.0 / period_s, "to_rate_Hz": 1e9 / SAMPLE_PERIOD_NS, "up": up, "down": down,
                     "method": "scipy.signal.resample_poly (polyphase FIR, Kaiser window beta=5: anti-alias "
                               "low-pass at the lower Nyquist frequency); digital channel: sample-and-hold",
                     "reason": f"the source period {period_ns:.9g} ns is not a whole number of ns"}

    # --- channels, counts, events
    cal = dict(calibration or {})
    specs, cols, quant = [], [], {}
    for target, x in values.items():
        phys, unit, sensor = CHANNELS[target]
        if target == "digital":
            counts, scale, offset, how, dtype = x, 1.0, 0.0, "words", "uint16"
        else:
            counts, scale, offset, how = quantise(x)
            dtype = "int32"
        recorded = {k: v for k, v in source.calibration.get(target, {}).items()
                    if k not in ("adc", "scale_per_count", "offset", "imported")}
        calib = _calibration(target, {**recorded, **cal.get(target, {})})
        calib["imported"] = {**how_map[target], "quantisation": how}
        if target == "digital":
            calib.setdefault("index_bit", 0)
        specs.append(ChannelSpec(name=target, physical_name=phys, units=unit, scale=scale, offset=offset,
                                 raw_dtype=dtype, sensor=sensor, calibration=calib))
        cols.append(counts)
        quant[target] = how
    edges = None
    if "digital" in values:
        edges = _rising_edges((values["digital"] >> 0) & 1)
        edges = edges[~all_empty[edges]] if all_empty.any() else edges

    record = {"source_file": str(source.path), "source_name": source.path.name, "format": source.format,
              "map": how_map, "source_sample_period_s": period_s, "resampled": resampled,
              "quantisation": quant, "labrig_import": True}
    tmp = output.with_name(f".{output.name}.{os.getpid()}.importing")
    _remove(tmp)
    try:
        writer = SessionWriter(tmp, specs, sample_period_ns=sample_period_ns, conditions=cond,
                               rig={"source": "imported", "imported_from": str(source.path)},
                               operator=operator, notes=notes, transport_urls=[f"file://{source.path.resolve()}"],
                               journal=False, event_names=("crank_index",))
        try:
            _append_with_gaps(writer, cols, all_empty)
            if edges is not None:
                writer.add_events("crank_index", edges)
            writer.set_attrs(**{"import": record, "source_metadata": source.metadata})
        except BaseException:
            writer.close("failed", "import failed")
            raise
        writer.close("complete")
        os.replace(tmp, output)  # (atomic: an existing output, with force, stays whole until now)
    except BaseException:
        _remove(tmp)
        raise
    summary = {"path": str(output), "source": str(source.path), "format": source.format, "n_samples": n,
               "sample_period_ns": sample_period_ns, "channels": [s.name for s in specs],
               "crank_index_pulses": 0 if edges is None else int(edges.size),
               "gap_samples": int(all_empty.sum()), "resampled": resampled, "conditions": cond,
               "quantisation": quant}
    return summary


def _remove(tmp: Path) -> None:
    for p in (tmp, Path(str(tmp) + ".journal"), Path(str(tmp) + ".lock")):
        p.unlink(missing_ok=True)


def _append_with_gaps(writer, cols: list[np.ndarray], gap: np.ndarray, block: int = 1 << 20) -> None:
    """Append the channels' counts; runs of ``gap`` samples become the session's gaps."""
    n = gap.size
    if not gap.any():
        starts, stops = np.array([0]), np.array([n])
    else:
        edge = np.diff(np.concatenate(([1], gap.astype(np.int8), [1])))
        starts, stops = np.flatnonzero(edge == -1), np.flatnonzero(edge == 1)
    for a, b in zip(starts, stops):  # loop over the recorded runs between gaps
        for s in range(int(a), int(b), block):
            e = min(s + block, int(b))
            if s > writer.n_samples:
                writer.add_gap(writer.n_samples, s - writer.n_samples, "empty rows in the source file")
            raw = np.empty((e - s, len(cols)), dtype=np.int64)
            for j, c in enumerate(cols):
                raw[:, j] = c[s:e]
            writer.append(s, raw)
    if writer.n_samples < n:
        writer.add_gap(writer.n_samples, n - writer.n_samples, "empty rows in the source file")


def _resample(values: dict[str, np.ndarray], up: int, down: int) -> tuple[dict[str, np.ndarray], int]:
    """Resample every channel by up/down: analog ones with resample_poly, the digital one by sample-and-hold."""
    from scipy.signal import resample_poly

    n_in = next(iter(values.values())).size
    n_out = -(-n_in * up // down)
    out = {}
    for name, x in values.items():
        if name == "digital":
            src = (np.arange(n_out, dtype=np.int64) * down) // up
            out[name] = x[np.minimum(src, n_in - 1)]
        else:
            y = resample_poly(x, up, down)
            out[name] = y[:n_out]
    return out, n_out
