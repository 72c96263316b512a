"""The impact detector's parameters and its result table (split from :mod:`labrig.analysis.signals.impacts`,
which re-exports every name here; the method and the reason for every default: docs/analysis.md §2)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from labrig.analysis.signals.cycles import FS

MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4): MAD of a normal distribution -> standard deviation

IMPACT_COLUMNS = ("t_s", "sample", "revolution", "crank_angle_deg", "peak_m_s2", "prominence_m_s2", "envelope_m_s2",
                  "excess_m_s2", "peak_sample", "size_m_s2", "floor_m_s2", "snr")


@dataclass(frozen=True)
class ImpactParams:
    """Parameters of :func:`detect_impacts`.

    Attributes
    ----------
    highpass_hz : float or None
        Corner of the zero-phase Butterworth high-pass (Hz) — the band where the impact energy lies; ``None``
        skips filtering (then give a baseline). 600 Hz (docs/analysis.md §2): an impact is a contact much
        shorter than the structure's periods, so it rings the structure's local modes (bracket, sensor mount,
        follower: ~0.9-1.8 kHz) up to the DAQ's ~1.6 kHz anti-alias corner; below the corner lie the smooth
        ideal-joint curve (harmonics of the 4.6-9.2 Hz crank frequency, < 200 Hz: attenuated 1e-4 in power and
        more), mains hum and its harmonics to the 11th (550 Hz) and the coupler's bending modes (steel-5mm
        81 / 323 Hz, the flexible couplers lower: 323 Hz is attenuated to 0.005 in power), which ring for tens
        of ms after an impact. 700 Hz (the former corner) lost the soft impacts of the flexible couplers at
        small clearance (steel-2mm, 277 rpm, 0.5 mm: 4 sigma, recall 0.38); 450-550 Hz let the 323 Hz mode's
        ringing grow into clusters of 0.25-0.37 x the impact.
    filter_order : int
        Butterworth order (applied forwards and backwards by sosfiltfilt: effective order doubles).
    envelope_s : float
        Window of the RMS envelope sqrt(moving mean of hp^2) (s).
    threshold_sigma : float
        Minimum envelope height as a multiple of the local noise floor sigma (the RMS envelope of white noise
        is ~1 sigma; with a 5-sample window P(env > 4 sigma) = P(chi2_5 > 80) ~ 1e-15 per sample, so Gaussian
        noise alone gives no false impact in years of recording, and Laplace noise ~0.006 per revolution).
        4: as low as that allows, because a burst's envelope peak is only ~0.5-0.7 x its peak |a| and part of
        its energy lies below the band: a burst 10 x the noise rms reaches ~6 sigma of the band (recall 1.00
        from 8 x on the independent corpus, docs/analysis.md §2).
    prominence_sigma : float
        Minimum prominence as a multiple of the robust noise sigma.
    min_height_m_s2 : float
        Absolute floor of the height threshold (m/s^2), guards against a near-zero noise estimate.
    refractory_s : float
        Minimum separation of two impacts (s); find_peaks keeps the larger of two closer peaks.
    min_width_s : float
        Minimum width of the envelope peak at half prominence (s); 0 disables the test.
    min_relative_prominence : float
        Minimum prominence / height of the envelope peak: a new impact rises from (near) the noise floor,
        a bump in the decaying ringing tail of a larger impact does not.
    noise_m_s2 : float or None
        Fixed noise floor sigma (m/s^2); ``None`` (default) estimates it from the data, block by block.
    noise_block_s : float
        Length of the blocks (s) of the sliding noise floor: the floor of each block of ``noise_block_s``
        (aligned to absolute sample indices, so chunking cannot change it) is the robust sigma (MAD with the
        loud bursts masked, see :func:`estimate_noise`) of the band-passed samples of that block that no gap
        touches. 4 s = 18-37 revolutions at 277-554 rpm: long enough for a stable MAD (~16 000 samples,
        ~1 % standard error) even with 20 % of the samples inside bursts, short enough to follow drifting
        noise, a warming amplifier or a hum that comes and goes.
    gap_guard_s : float
        Guard band (s) beside every masked (gap) sample, on each side: samples there take no part in the noise
        floor and an impact whose onset or peak lies there is not reported (its count is unknown, not zero).
        5 ms: the gap is bridged linearly, so what is left at its edges is a kink of the smooth curve plus
        the noise's own step (a few noise sigmas at most); the zero-phase 4th-order 600 Hz high-pass answers a
        unit step with a transient below 1e-3 beyond 3.7 ms and below 1e-4 beyond 5.6 ms on either side
        (docs/analysis.md §2), i.e. far below the noise beyond the guard; plus half the envelope window.
    peak_window_s : float
        Half-width of the window in which the raw peak ``peak_m_s2`` is searched (s).
    locate : {"onset", "peak"}
        Where an impact is placed. ``"onset"`` (default): the bursts of one **episode** — a bounce train: the
        envelope never stays below ``episode_level_sigma`` x the floor for ``episode_quiet_s`` between them —
        are one impact, represented by its largest burst and dated at the episode's first contact: the first
        stretch of the episode whose envelope reaches ``max(episode level, episode_fraction x the episode's
        envelope peak)``, at the sample where it rose through ``onset_fraction`` x its own peak, then the first
        sample there with |hp| above that level (:mod:`~labrig.analysis.signals.impact_episodes`). A clearance
        impact is a first contact followed within a few ms by rebounds whose largest may come later, so the
        first contact is the physical impact instant. ``"peak"``: every burst the finder keeps (no episodes),
        at the largest |hp| at its envelope maximum.
    onset_fraction : float
        Level of the onset search on the episode's first contact, as a fraction of that contact's own envelope
        peak (for a single burst: its half-peak rise, the rule before episodes). 0.5: the zero-phase band
        filter leaks ahead of a sharp onset (a decaying sinusoid that starts at full amplitude rises through
        0.15 x its peak ~1 ms early, tests/test_impacts.py::test_detects_exactly_the_impacts); half the peak
        is clear of that leak and lies within a sample or two of the onset.
    episode_fraction : float
        Which contact is the episode's first: the first stretch whose envelope reaches this fraction of the
        episode's envelope peak. 0.15: a bounce train's first contact may be a graze at 0.3 x its hardest
        contact (tests/independent_signals.py, "Bounce trains"), whose envelope stays above ~0.2 x the
        episode's peak; smaller stretches before the train (a noise excursion, the filter's leak) are skipped.
    episode_quiet_s : float
        A burst starts a new episode only when the envelope has stayed below the episode level for at least
        this long (s) since the activity before it. 4 ms: the contacts of a bounce train follow each other
        2-5 ms apart onset to onset (the journal's rebound flight across the clearance), and a contact that
        matters (>= ~5 x the noise rms) rings above the episode level for >= ~1 ms (local
        modes decaying with 1-4 ms time constants), so a train is never quiet for 4 ms between contacts; the
        structure at rest for 4 ms has let an impact's ringing die into the noise, and what comes next is a new
        event — the stick-slip chatter 10-25 ms after an impact in the realistic simulator (steel-5mm, 554 rpm,
        1 mm) follows 4-6 ms of rest: with 5 ms it joined the impact's episode in 61 % of the revolutions, with
        4 ms in none; on the corpus' trains 4 and 5 ms score the same (docs/analysis.md §2, "Bounce trains").
        The impacts of a revolution lie >= 20 degrees of crank apart (>= 6 ms at 554 rpm).
    episode_level_sigma : float
        The level (x the noise floor sigma) below which the envelope is quiet, for episodes. 2.5: the RMS
        envelope of Gaussian band noise over 5 samples exceeds 2.5 sigma with probability P(chi2_5 > 31) ~ 1e-5
        per sample (a quiet stretch of 4 ms = 16 samples is broken by noise ~2e-4 of the time), and it keeps
        a train together whose contacts' ringing falls below the detection threshold (4 sigma) between
        contacts: on the corpus' trains with two impacts per revolution (the second 0.3 x the first) at 5-10
        m/s^2 noise, a quiet level of 4 sigma split the small trains and dated them at a later contact
        (precision 0.69 at 415 rpm / 0.5 mm / 5 m/s^2 and 0.89 at 554 rpm / 1 mm / 10 m/s^2; 2.5 sigma: 0.87
        and 0.98, 10 s sessions).
    episode_max_s : float
        Longest episode (s): activity lasting longer is cut into episodes of this span. 0.1 s: the longest
        bounce trains seen (identified rig model, 554 rpm, 1 mm: 27 contacts over 44 ms) fit with room, and it
        stays below the chunk context (``context_samples``, >= 0.25 s), so chunking cannot change the grouping.
    ideal_peak_m_s2 : float or None
        Peak |a| of the ideal-joint (rigid-body) sensor-axis acceleration for the session's conditions (m/s^2),
        the scale of the impact definition (an impact is a spike that stands out of the ideal-joint curve by a
        sizeable fraction of that curve's own peak; ``response.visible_impacts`` uses 1.0 x). ``None``
        (default, no model): no such test, only the noise thresholds above — every transient 4 sigma above
        the noise counts, including small deterministic ripple (stick-slip of the journal in the sleeve).
    min_excess_fraction : float
        With ``ideal_peak_m_s2``: a detection is kept only if its excess — max |residual| over the burst, from
        ``peak_window_s`` before the onset to ``peak_window_s`` after the envelope peak — reaches
        ``max(threshold_sigma * sigma, min_excess_fraction * ideal_peak_m_s2)``. The residual is
        ``accel - baseline`` when a baseline (the ideal-joint curve at the crank angle) is given — the same
        quantity the impact definition measures — else the high-passed signal, which keeps only the part of a
        spike above ``highpass_hz`` and so under-reads slow spikes (give the baseline where a model exists).
        0.85: see docs/analysis.md §2 (physical argument and sensitivity scan).
    """

    highpass_hz: float | None = 600.0
    filter_order: int = 4
    envelope_s: float = 0.00125
    threshold_sigma: float = 4.0
    prominence_sigma: float = 3.0
    min_height_m_s2: float = 1.0
    refractory_s: float = 0.010
    min_width_s: float = 0.0
    min_relative_prominence: float = 0.5
    noise_m_s2: float | None = None
    noise_block_s: float = 4.0
    peak_window_s: float = 0.002
    locate: str = "onset"
    onset_fraction: float = 0.5
    episode_fraction: float = 0.15
    episode_quiet_s: float = 0.004
    episode_level_sigma: float = 2.5
    episode_max_s: float = 0.1
    ideal_peak_m_s2: float | None = None
    min_excess_fraction: float = 0.85
    gap_guard_s: float = 0.005

    def context_samples(self, fs: float) -> int:
        """Samples of context each side of a sample on which its detection depends (for chunk overlap)."""
        return int(np.ceil(fs * max(0.25, 6 * self.refractory_s + 4 * self.envelope_s + 2 * self.peak_window_s)))


@dataclass
class ImpactTable:
    """Detected impacts (one row per impact), columns as numpy arrays.

    ``t_s`` (s, absolute sample / fs) and ``sample`` (absolute index): the burst **onset**; ``peak_sample``:
    the sample of the burst's largest band-passed |a| (onset <= peak_sample); ``revolution`` (-1 if no crank
    angle), ``crank_angle_deg`` (0..360 at the onset, NaN if no crank angle); ``size_m_s2``: that largest
    band-passed |a| (m/s^2, the impact's size in the detection band); ``floor_m_s2``: the local noise floor
    sigma of the band (m/s^2, the block's); ``snr``: envelope peak / floor (the threshold is stated in it);
    ``peak_m_s2`` (max |raw acceleration| over the burst, smooth curve included), ``prominence_m_s2``
    (envelope prominence), ``envelope_m_s2`` (envelope peak), ``excess_m_s2`` (max |accel - baseline| over the
    burst, or max |band-passed| without a baseline). Also: ``noise_m_s2`` (median floor over the blocks).
    """

    t_s: np.ndarray
    sample: np.ndarray
    revolution: np.ndarray
    crank_angle_deg: np.ndarray
    peak_m_s2: np.ndarray
    prominence_m_s2: np.ndarray
    envelope_m_s2: np.ndarray
    excess_m_s2: np.ndarray
    peak_sample: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    size_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    floor_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    snr: np.ndarray = field(default_factory=lambda: np.zeros(0))
    noise_m_s2: float = float("nan")
    fs: float = FS

    def __len__(self) -> int:
        return int(self.sample.size)

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame({c: getattr(self, c) for c in IMPACT_COLUMNS})

    def to_records(self) -> np.recarray:
        return self.to_frame().to_records(index=False)

    def take(self, mask_or_idx: np.ndarray) -> "ImpactTable":
        return replace(self, **{c: getattr(self, c)[mask_or_idx] for c in IMPACT_COLUMNS})

    @classmethod
    def empty(cls, fs: float = FS, noise_m_s2: float = float("nan")) -> "ImpactTable":
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(z, zi, zi.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), zi.copy(), z.copy(), z.copy(),
                   z.copy(), noise_m_s2, fs)

    @classmethod
    def concatenate(cls, tables: list["ImpactTable"]) -> "ImpactTable":
        if not tables:
            return cls.empty()
        kw = {c: np.concatenate([getattr(t, c) for t in tables]) for c in IMPACT_COLUMNS}
        return cls(**kw, noise_m_s2=tables[0].noise_m_s2, fs=tables[0].fs)

    def per_revolution_counts(self, revolutions: np.ndarray) -> pd.Series:
        """Number of impacts in each of the given revolutions (revolutions without impacts count 0)."""
        revs = np.asarray(revolutions, dtype=np.int64)
        counts = pd.Series(self.revolution).value_counts()
        return pd.Series(counts.reindex(revs, fill_value=0).to_numpy(), index=pd.Index(revs, name="revolution"),
                         name="n_impacts")
