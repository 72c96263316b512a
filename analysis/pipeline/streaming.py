"""The one streaming pass over a session: chunks in; per-revolution tables, cycle profiles and impacts out.

:class:`ChunkReader` reads the analysed channels chunk by chunk (gap samples bridged, ADC-rail samples
counted); :class:`ImpactCollector` runs the chunk-exact impact detector and dates each impact with the crank
angle of the buffer it falls in; :class:`RevolutionAccumulator` holds the unfinished revolution between chunks
(a buffer that starts at an index pulse) and reduces every complete revolution exactly once: acceleration
peaks, strain, crank torque, speed fluctuation and the running cycle profiles. Memory is bounded by the chunk
size plus the per-revolution rows.
"""
from __future__ import annotations

import mmap
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from labrig.analysis.pipeline.params import PROFILE_CHANNELS, PipelineParams
from labrig.analysis.signals import kernel
from labrig.analysis.signals.cycles import TWO_PI, CrankAngle, crank_angle, crank_angle_at, per_revolution_reduce
from labrig.analysis.signals.impacts import IMPACT_COLUMNS, ImpactParams, ImpactStream, ImpactTable, annotate_impacts
from labrig.analysis.signals.strain import BridgeConfig, strain_per_revolution, tare, volts_to_microstrain
from labrig.analysis.signals.torque import crank_torque_from_current, speed_fluctuation_columns, torque_columns
from labrig.errors import AnalysisError, UsageError


class _Profile:
    """Running sum / sum of squares of per-revolution curves on a crank-angle grid."""

    def __init__(self, n_bins: int) -> None:
        self.n_bins = n_bins
        self.sum = np.zeros(n_bins)
        self.sq = np.zeros(n_bins)
        self.n = 0

    def add(self, matrix: np.ndarray) -> None:
        if matrix.shape[0]:
            self.sum += matrix.sum(axis=0)
            self.sq += (matrix * matrix).sum(axis=0)
            self.n += matrix.shape[0]

    def result(self) -> dict:
        angle = np.arange(self.n_bins) * (360.0 / self.n_bins)
        if self.n == 0:
            nan = np.full(self.n_bins, np.nan)
            return {"angle_deg": angle, "mean": nan, "std": nan.copy(), "n": 0}
        mean = self.sum / self.n
        var = (self.sq - self.n * mean**2) / max(self.n - 1, 1)
        return {"angle_deg": angle, "mean": mean, "std": np.sqrt(np.maximum(var, 0.0)), "n": self.n}


def _rev_matrices(signals: dict[str, np.ndarray], crank: CrankAngle, n_bins: int,
                  revolutions: np.ndarray) -> dict[str, np.ndarray]:
    """Each signal of the given complete revolutions on a uniform crank-angle grid (rows = revolutions).

    Same values as ``resample_to_angle(x, crank, n_bins).matrix`` for those revolutions, without the cycle
    median / std (not needed for running means; the median's partition was half of the pipeline's time)."""
    if revolutions.size == 0:
        return {k: np.zeros((0, n_bins)) for k in signals}
    grid = np.arange(n_bins) / n_bins
    targets = (crank.index_angle_rad + TWO_PI * (revolutions[:, None] + grid[None, :])).ravel()
    shape = (revolutions.size, n_bins)
    curves = kernel.interp_many(targets, crank.angle_rad, list(signals.values()))  # np.interp of each
    return {k: v.reshape(shape) for k, v in zip(signals, curves)}


def _rails(spec) -> tuple[float, float] | None:
    """Physical values of the lowest and highest raw count of a channel (None for float raw types)."""
    try:
        info = np.iinfo(np.dtype(getattr(spec, "raw_dtype", "uint16")))
    except (TypeError, ValueError):
        return None
    lo = info.min * spec.scale + spec.offset
    hi = info.max * spec.scale + spec.offset
    return (min(lo, hi), max(lo, hi))


def _bridge_from_calibration(cal: dict) -> BridgeConfig:
    try:
        return BridgeConfig.from_calibration(cal)
    except UsageError as exc:
        raise AnalysisError(f"strain_bridge calibration cannot be used ({exc}); recalibrate the channel") from exc


def _gap_mask(gaps: np.ndarray, lo: int, hi: int) -> np.ndarray:
    mask = np.zeros(hi - lo, dtype=bool)
    for first, count in gaps:  # loop over gaps (few), not samples
        a, b = max(int(first), lo), min(int(first + count), hi)
        if b > a:
            mask[a - lo:b - lo] = True
    return mask


def _bridge(x: np.ndarray, mask: np.ndarray, last_valid: dict, name: str) -> np.ndarray:
    """``x`` with its masked (gap) samples bridged linearly between the recorded neighbours in the chunk (held
    at the nearest recorded value at a chunk edge, or the last recorded value of the previous chunk)."""
    x = x.copy()
    good = np.flatnonzero(~mask)
    bad = np.flatnonzero(mask)
    if good.size:
        x[bad] = np.interp(bad, good, x[good])
        last_valid[name] = float(x[good[-1]])
    else:
        x[bad] = last_valid.get(name, 0.0)
    return x


# ----------------------------------------------------------------------------------------------- the channels
@dataclass(frozen=True)
class ChannelPlan:
    """Which recorded channel feeds which quantity (None: not analysed).

    ``strain_kind`` is ``"bridge"`` (volts, converted with ``bridge``) or ``"channel"`` (microstrain already);
    ``torque_kind`` is ``"current"`` (A, converted with the drive constants) or ``"channel"`` (N·m already).
    """

    strain_name: str | None = None
    strain_kind: str | None = None
    bridge: BridgeConfig | None = None
    torque_name: str | None = None
    torque_kind: str | None = None
    speed_name: str | None = None

    @property
    def names(self) -> list[str]:
        """The channels read, acceleration first."""
        return ["accel"] + [n for n in (self.speed_name, self.strain_name, self.torque_name) if n]

    @classmethod
    def for_channels(cls, channels: dict, p: PipelineParams) -> ChannelPlan:
        """The plan for a session's ``channels`` (name -> spec); ``p.impacts_only``: no strain, no torque."""
        speed = "tach" if "tach" in channels and channels["tach"].units == "rpm" else None
        if p.impacts_only:
            return cls(speed_name=speed)  # crank angle, impacts and the per-revolution acceleration only
        strain: dict = {}
        if "strain_bridge" in channels:
            strain = {"strain_name": "strain_bridge", "strain_kind": "bridge",
                      "bridge": _bridge_from_calibration(channels["strain_bridge"].calibration or {})}
        elif "strain" in channels and "microstrain" in channels["strain"].units:
            strain = {"strain_name": "strain", "strain_kind": "channel"}
        torque: dict = {}
        if "current" in channels:
            torque = {"torque_name": "current", "torque_kind": "current"}
        elif "input_torque" in channels:
            torque = {"torque_name": "input_torque", "torque_kind": "channel"}
        return cls(speed_name=speed, **strain, **torque)

    def initial_strain_zero(self, channels: dict, p: PipelineParams) -> float | None:
        """The bridge zero (V) known before the first revolution, or None (tare on the first revolution)."""
        if self.strain_kind != "bridge" or p.strain_zero == "first_revolution":
            return None
        if p.strain_zero == "calibration":
            return float(channels["strain_bridge"].calibration.get("zero_offset_V", 0.0))
        try:
            return float(p.strain_zero)
        except (TypeError, ValueError):
            raise UsageError(f"strain_zero must be 'first_revolution', 'calibration' or volts, "
                             f"got {p.strain_zero!r}") from None


class ChunkReader:
    """The analysed channels of a session chunk by chunk: gap samples bridged linearly (raw 0 counts would read
    as the negative rail), recorded samples at an ADC rail counted per channel."""

    def __init__(self, reader, names: list[str], channels: dict, gaps: np.ndarray, chunk_samples: int) -> None:
        self.reader, self.names, self.gaps, self.chunk_samples = reader, names, gaps, chunk_samples
        self.rails = {n: _rails(channels[n]) for n in names}
        self.saturated = dict.fromkeys(names, 0)
        self.valid = 0
        self.last_valid: dict[str, float] = {}

    def chunks(self):
        """Yield ``(lo, hi, data, gap_mask)`` for consecutive sample ranges covering the session."""
        n_total = int(self.reader.n_samples)
        for lo in range(0, n_total, self.chunk_samples):
            hi = min(lo + self.chunk_samples, n_total)
            data = self.reader.read(self.names, lo, hi)
            gmask = _gap_mask(self.gaps, lo, hi)
            self._count(data, gmask)
            yield lo, hi, self._bridged(data, gmask), gmask

    def saturation_fraction(self) -> dict[str, float]:
        """Per channel: the fraction of the recorded samples at an ADC rail."""
        return {n: (self.saturated[n] / self.valid if self.valid else 0.0) for n in self.names}

    def _count(self, data: dict, gmask: np.ndarray) -> None:
        n_gap = int(np.count_nonzero(gmask))
        self.valid += gmask.size - n_gap
        for n in self.names:
            r = self.rails[n]
            if r is not None:
                x = data[n][~gmask] if n_gap else data[n]  # no copy for a chunk without gaps (most)
                if x.size and x.min() > r[0] and x.max() < r[1]:
                    continue  # no sample at a rail (two reductions instead of two comparisons and a count)
                self.saturated[n] += int(np.count_nonzero((x <= r[0]) | (x >= r[1])))

    def _bridged(self, data: dict, gmask: np.ndarray) -> dict:
        if gmask.any():
            return {n: _bridge(np.asarray(data[n], dtype=float), gmask, self.last_valid, n) for n in self.names}
        for n in self.names:
            self.last_valid[n] = float(data[n][-1]) if len(data[n]) else self.last_valid.get(n, 0.0)
        return data


class IdealBaseline:
    """The ideal-joint curve (one period on a uniform crank-angle grid) at any sample, the crank angle linear
    between the index pulses (the values of ``crank_angle_at``, extrapolated with the first / last interval;
    chunk-independent), computed with two chunk-sized temporaries."""

    def __init__(self, curve: np.ndarray, pulses: np.ndarray) -> None:
        self.n_grid = curve.size
        self.values = np.append(curve, curve[0])  # one period on grid positions 0..n (uniform grid)
        self.grid_pos = np.arange(self.n_grid + 1, dtype=float)
        self.pulses = pulses.astype(float)
        self.pulse_pos = self.n_grid * np.arange(pulses.size, dtype=float)

    def at(self, lo: int, hi: int) -> np.ndarray:
        """The curve at samples ``lo .. hi-1``."""
        pulses, n_grid = self.pulses, self.n_grid
        pos = np.arange(lo, hi, dtype=float)
        head, tail = pos < pulses[0], pos > pulses[-1]
        ext_head = self.pulse_pos[0] - (pulses[0] - pos[head]) * (n_grid / (pulses[1] - pulses[0]))
        ext_tail = self.pulse_pos[-1] + (pos[tail] - pulses[-1]) * (n_grid / (pulses[-1] - pulses[-2]))
        pos = np.interp(pos, pulses, self.pulse_pos)
        pos[head], pos[tail] = ext_head, ext_tail
        np.mod(pos, n_grid, out=pos)
        return np.interp(pos, self.grid_pos, self.values)


# ----------------------------------------------------------------------------------------------- impacts
#: the impact columns kept during the pass: ``t_s`` (sample / fs) and ``snr`` (envelope / floor) are derived
_STORED_COLUMNS = tuple(c for c in IMPACT_COLUMNS if c not in ("t_s", "snr"))


class ImpactCollector:
    """The chunk-exact impact detector and the crank angle of each impact.

    The detector emits an impact up to a noise block after its sample, so the crank angles of the recent
    buffers are kept (a few MB) until no later impact can fall into them; ``pending`` holds the impacts not
    dated yet, ``parts`` the dated ones."""

    def __init__(self, fs: float, params: ImpactParams, threads: int = 1) -> None:
        self.stream = ImpactStream(fs, params, threads=threads)
        self.pending: list[ImpactTable] = []
        self.parts = _Columns()  # the dated impacts (IMPACT_COLUMNS)
        self.cranks: list[tuple[int, int, CrankAngle]] = []  # recent crank angles and the range each is final for

    def detect(self, accel: np.ndarray, baseline: np.ndarray | None, gap_mask: np.ndarray
               ) -> tuple[ImpactTable, int]:
        """The detector on one chunk (it masks the gap samples and a guard band beside them itself): the impacts
        that became final, and the sample up to which it has emitted them (taken with them, on the detector's
        thread: the impacts may be dated while it searches the next chunk, see :meth:`date`)."""
        return self.stream.push(accel, baseline, gap_mask), self.stream.emitted_up_to

    def close(self) -> None:
        """The end of the record: the detector's last impacts."""
        self.keep(self.stream.finish())

    def add_crank(self, crank: CrankAngle, upto: int | None) -> None:
        """A buffer's crank angle, final up to sample ``upto`` (all of it if None), to date impacts with."""
        lo = crank.sample_offset
        self.cranks.append((lo, lo + crank.n_samples if upto is None else upto, crank))

    def date(self, emitted_up_to: int | None = None) -> None:
        """Date the pending impacts with the recent buffers' crank angles, then forget the buffers no later
        impact can fall into. ``emitted_up_to``: the detector's mark when the last of them was emitted (default:
        its mark now). The buffers' ranges do not overlap, so an impact gets the same angle whichever call
        dates it."""
        if self.pending:
            tab = ImpactTable.concatenate(self.pending)
            done = np.zeros(len(tab), dtype=bool)
            for c_lo, c_hi, c in self.cranks:  # a handful of recent buffers
                sel = (tab.sample >= c_lo) & (tab.sample < c_hi) & ~done
                if sel.any():
                    self._store(annotate_impacts(tab.take(sel), c))
                    done |= sel
            rest = tab.take(~done)
            self.pending = [rest] if len(rest) else []
        mark = self.stream.emitted_up_to if emitted_up_to is None else emitted_up_to
        oldest = mark - self.stream.overlap - 1  # no impact emitted after the mark lies before
        self.cranks[:] = [e for e in self.cranks if e[1] > oldest]

    def table(self, pulses: np.ndarray, fs: float) -> ImpactTable:
        """Every impact in sample order, each dated (impacts no buffer covered: linear between the pulses)."""
        if self.pending:  # impacts the last buffer did not cover (cannot happen unless the session is empty)
            tab = ImpactTable.concatenate(self.pending)
            ang, rev = crank_angle_at(tab.sample, pulses, fs, clean=False)
            self._store(replace(tab, revolution=rev, crank_angle_deg=np.degrees(np.mod(ang, TWO_PI))))
        noise = self.stream.noise
        if self.parts.n:
            cols = self.parts.arrays()
            # the two derived columns, not stored: computed as the detector computes them (the same values)
            impacts = ImpactTable(t_s=cols["sample"] / self.stream.fs, snr=cols["envelope_m_s2"] / cols["floor_m_s2"],
                                  **cols, fs=fs)
            del cols
        else:
            impacts = ImpactTable.empty(fs, float(noise or np.nan))
        self.parts = _Columns()  # the rows are in the table now: do not hold them twice
        if np.any(np.diff(impacts.sample) < 0):  # in sample order already unless the buffers dated out of order
            impacts = impacts.take(np.argsort(impacts.sample, kind="stable"))
        impacts.noise_m_s2 = float(noise) if noise is not None else float("nan")
        impacts.fs = fs
        return impacts

    def _store(self, table: ImpactTable) -> None:
        self.parts.add({c: getattr(table, c) for c in _STORED_COLUMNS})

    def keep(self, got: ImpactTable) -> None:
        """Hold impacts the detector returned until a crank angle dates them."""
        if len(got):
            self.pending.append(got)


# ----------------------------------------------------------------------------------------------- revolutions
def _long_lived_empty(n: int, dtype: np.dtype) -> np.ndarray:
    """``np.empty(n, dtype)`` for an array that lives through the whole pass: from 64 KB on, in its own
    anonymous memory map instead of malloc's heap (where it would sit among the chunk temporaries and keep the
    heap from shrinking), its pages resident only once written (unused capacity costs address space only);
    the map is released with the array."""
    dtype = np.dtype(dtype)
    nbytes = n * dtype.itemsize
    if nbytes < 1 << 16:
        return np.empty(n, dtype=dtype)
    # private (copy-on-write across a fork, as malloc's memory is); Python's default for an anonymous map is shared
    return np.frombuffer(mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE), dtype=dtype, count=n)


class _Columns:
    """Rows appended chunk by chunk into one array per column that grows by doubling.

    The result tables grow with the session; kept as a few contiguous arrays (reallocated ~log2(n) times)
    instead of thousands of per-chunk pieces, they neither cost a Python object per piece nor scatter
    long-lived blocks among the chunk temporaries (which kept the heap from shrinking: a peak RSS that grew
    with the session): the large ones live in their own memory maps (:func:`_long_lived_empty`), where the
    unused capacity is never resident. :meth:`arrays` trims them without a second copy of the rows. Values and
    dtypes are those of ``np.concatenate`` of the pieces."""

    def __init__(self) -> None:
        self.names: list[str] | None = None
        self.cols: dict[str, np.ndarray] = {}
        self.n = 0

    def add(self, cols: dict[str, np.ndarray]) -> None:
        if self.names is None:
            self.names = list(cols)
        k = len(cols[self.names[0]]) if self.names else 0
        cap = len(self.cols[self.names[0]]) if self.cols else 0
        grow = max(2 * cap, self.n + k, 256) if self.n + k > cap else cap
        for c in self.names:
            v = np.asarray(cols[c])
            old = self.cols.get(c)
            dtype = v.dtype if old is None else np.result_type(old.dtype, v.dtype)
            if old is None or grow != cap or dtype != old.dtype:
                new = _long_lived_empty(grow, dtype)
                if old is not None:
                    new[:self.n] = old[:self.n]
                self.cols[c] = old = new
            old[self.n:self.n + k] = v
        self.n += k

    def arrays(self) -> dict[str, np.ndarray]:
        """The columns, compact: a memory-mapped column as a view of its rows (its unwritten capacity was never
        resident), a small one trimmed by a copy. The store keeps them: rows added later go into new arrays, so
        arrays returned before stay as they were."""
        for c in self.names or []:
            col = self.cols[c]
            if col.size != self.n:
                self.cols[c] = col[:self.n].copy() if col.flags.owndata else col[:self.n]  # mapped: a view
        return dict(self.cols)


class _Rows:
    """Per-revolution rows collected chunk by chunk (:class:`_Columns`), one table at the end (a pandas
    DataFrame per chunk cost ~1 ms and a few kB each; the values, dtypes and column order are those of
    ``pd.concat``)."""

    def __init__(self) -> None:
        self.store = _Columns()

    def __bool__(self) -> bool:
        return self.store.names is not None

    def add(self, columns: dict[str, np.ndarray] | pd.DataFrame, drop: np.ndarray | None = None) -> None:
        """Append rows (``drop``: without those whose ``revolution`` is in it); a table without columns adds
        nothing."""
        cols = {str(c): np.asarray(columns[c]) for c in columns}
        if not cols:
            return
        if self.store.names is not None and list(cols) != self.store.names:
            raise AnalysisError(f"per-revolution rows changed columns ({list(cols)} after {self.store.names})")
        if drop is not None and drop.size and "revolution" in cols:
            keep = ~np.isin(cols["revolution"], drop)
            cols = {c: v[keep] for c, v in cols.items()}
        self.store.add(cols)

    def frame(self) -> pd.DataFrame:
        """All rows as one table (index 0..n-1)."""
        return pd.DataFrame(self.store.arrays()) if self else pd.DataFrame()


class RevolutionAccumulator:
    """The unfinished revolution between chunks and everything reduced from the complete ones.

    The buffer (``buf`` per channel, ``buf_gap`` its gap mask) starts at sample ``buf_start``, an index pulse
    once the first revolution is done; :meth:`append` adds a chunk and processes every revolution the buffer
    now holds whole, once, then keeps the samples from the last pulse on. Per-revolution rows collect in
    ``per_rev`` (``accel``, ``strain``, ``torque``, ``speed``), cycle curves in ``profiles``.
    """

    def __init__(self, plan: ChannelPlan, p: PipelineParams, pulses: np.ndarray, fs: float,
                 zero_V: float | None, impacts: ImpactCollector) -> None:
        self.plan, self.p, self.pulses, self.fs, self.impacts = plan, p, pulses, fs, impacts
        self.zero_V = zero_V  #: bridge zero (V); None until the first revolution's tare
        self.vib_df: pd.DataFrame | None = None  #: vibration fit of the first revolutions (dominant frequency)
        self.buf: dict[str, np.ndarray] = {n: np.zeros(0) for n in plan.names}
        self.buf_gap = np.zeros(0, dtype=bool)
        self.buf_start = 0
        self.per_rev: dict[str, _Rows] = {k: _Rows() for k in ("accel", "strain", "torque", "speed")}
        self.profiles = {k: _Profile(p.n_bins) for k in PROFILE_CHANNELS}
        self.kept_rev: list[np.ndarray] = []
        self.angle_mode = {"speed": 0, "linear": 0}
        self.n_rev_seen = 0

    def append(self, data: dict[str, np.ndarray], gap_mask: np.ndarray) -> None:
        """Add one chunk (gap samples bridged) and process the revolutions it completes."""
        self.buf = {n: np.concatenate((self.buf[n], data[n])) for n in self.buf}
        self.buf_gap = np.concatenate((self.buf_gap, gap_mask))
        self.process(final=False)

    def process(self, final: bool) -> None:
        """Process the complete revolutions of the buffer (``final``: the record ended, all of it)."""
        b0 = self.buf_start
        b1 = b0 + self.buf["accel"].size
        inside = self.pulses[(self.pulses >= b0) & (self.pulses < b1)]
        if (not final and inside.size < 2) or b1 <= b0:
            return  # wait for a whole revolution
        crank = self._crank(b0, b1, inside)
        last_pulse = int(inside[-1]) if inside.size else b0
        self.impacts.add_crank(crank, None if final else last_pulse)  # dated by ImpactCollector.date
        if inside.size >= 2:
            self._revolutions(crank, inside)
        if not final:
            cut = last_pulse - b0
            self.buf = {k: v[cut:] for k, v in self.buf.items()}
            self.buf_gap = self.buf_gap[cut:]
            self.buf_start = last_pulse

    def _crank(self, b0: int, b1: int, inside: np.ndarray) -> CrankAngle:
        # gap samples are bridged linearly (the tachometer too), so the speed-weighted angle holds across them
        spd = self._speed()
        use_speed = self.p.speed_weighted_angle and spd is not None and inside.size >= 1
        crank = crank_angle(b1 - b0, self.pulses, speed_rpm=spd if use_speed else None, fs=self.fs,
                            sample_offset=b0, clean=False, nonpositive="linear")  # a speed <= 0: linear
        self.angle_mode["speed" if crank.speed_weighted else "linear"] += 1
        return crank

    def _speed(self) -> np.ndarray | None:
        return self.buf[self.plan.speed_name] if self.plan.speed_name else None

    def _revolutions(self, crank: CrankAngle, inside: np.ndarray) -> None:
        red, good = self._accel_rows(crank)
        gap_rev = red["revolution"][~good]
        curves: dict[str, np.ndarray] = {"accel": self.buf["accel"]}
        if self.plan.strain_kind is not None:
            curves["strain"] = self._strain_rows(crank, inside, gap_rev)
        if self.plan.torque_kind is not None:
            curves["torque"] = self._torque_rows(crank, gap_rev)
        spd = self._speed()
        if spd is not None:
            self.per_rev["speed"].add(speed_fluctuation_columns(spd, crank), gap_rev)
            curves["speed"] = spd
        self._add_profiles(curves, crank, red["revolution"][good].astype(np.int64))

    def _accel_rows(self, crank: CrankAngle) -> tuple[dict, np.ndarray]:
        """Per-revolution acceleration peaks; returns the reduction and which revolutions were recorded enough."""
        red = per_revolution_reduce(self.buf["accel"], crank)
        coverage = np.ones(red["n"].size)
        if self.buf_gap.any():  # a revolution counts if enough of it was recorded (gaps bridged)
            gcum = np.concatenate(([0], np.cumsum(self.buf_gap)))
            st = red["start"] - self.buf_start
            coverage = 1.0 - (gcum[st + red["n"]] - gcum[st]) / np.maximum(red["n"], 1)
        good = coverage >= self.p.min_revolution_coverage
        self.per_rev["accel"].add({
            "revolution": red["revolution"][good], "start_sample": red["start"][good], "n_samples": red["n"][good],
            "coverage": coverage[good], "max_abs_m_s2": np.maximum(red["max"], -red["min"])[good]})
        self.n_rev_seen += int(red["n"].size)
        return red, good

    def _strain_rows(self, crank: CrankAngle, inside: np.ndarray, gap_rev: np.ndarray) -> np.ndarray:
        """Per-revolution strain; returns the strain (microstrain) of the buffer."""
        eps = self.buf[self.plan.strain_name]
        if self.plan.strain_kind == "bridge":
            if self.zero_V is None:
                self.zero_V = tare(eps, crank=crank, sample_offset=self.buf_start)
            eps = volts_to_microstrain(eps, self.plan.bridge, zero_V=self.zero_V)
        df = strain_per_revolution(eps, crank, vibration=self.p.strain_vibration)
        if not self.p.strain_vibration and self.vib_df is None:
            # the vibration fit of the first few revolutions only (cheap): the session's dominant frequency
            sub = slice(0, int(inside[min(self.p.vibration_revolutions, inside.size - 1)]) - self.buf_start)
            first = replace(crank, angle_rad=crank.angle_rad[sub], revolution=crank.revolution[sub])
            self.vib_df = strain_per_revolution(eps[sub], first, vibration=True)
        self.per_rev["strain"].add(df, gap_rev)
        return eps

    def _torque_rows(self, crank: CrankAngle, gap_rev: np.ndarray) -> np.ndarray:
        """Per-revolution crank torque; returns the torque (N·m) of the buffer."""
        p, x = self.p, self.buf[self.plan.torque_name]
        tq = crank_torque_from_current(x, kt_Nm_per_A=p.kt_Nm_per_A, noload_current_A=p.noload_current_A,
                                       ratio=p.pulley_ratio, efficiency=p.efficiency) \
            if self.plan.torque_kind == "current" else x
        self.per_rev["torque"].add(torque_columns(tq, crank, speed_rpm=self._speed()), gap_rev)
        return tq

    def _add_profiles(self, curves: dict[str, np.ndarray], crank: CrankAngle, good_revs: np.ndarray) -> None:
        p = self.p
        mats = _rev_matrices(curves, crank, p.n_bins, good_revs if p.cycle_profiles else good_revs[:0])
        for k, m in mats.items():
            self.profiles[k].add(m)
        if len(self.kept_rev) < p.keep_revolutions and mats["accel"].shape[0]:
            self.kept_rev.extend(mats["accel"][: p.keep_revolutions - len(self.kept_rev)])

    def revolution_table(self) -> pd.DataFrame:
        """The complete revolutions kept (coverage at least ``min_revolution_coverage``), one row each."""
        if not self.per_rev["accel"]:
            return pd.DataFrame(columns=["revolution", "start_sample", "n_samples", "coverage", "max_abs_m_s2"])
        return self.per_rev["accel"].frame()

    def rows(self, name: str) -> pd.DataFrame:
        """The per-revolution rows of ``name`` (``strain``, ``torque``, ``speed``) as one table."""
        return self.per_rev[name].frame()
