"""An independent test corpus for the impact detector: a rig of its own, written from the physics.

Nothing here comes from ``drivers/simulator.py`` or ``labrig.analysis`` (no model, no detector code): the
signals are built from what an accelerometer near a clearance joint records on a real four-bar rig, and the
sessions are written through labrig's session writer, then (optionally) re-acquired through the wire
protocol — encoder, a link that corrupts and drops bytes, the decoder and the acquisition — so the gaps are
the ones a real link makes.

The rig of this module
----------------------
* **Crank motion.** The drive holds a nominal speed; the four-bar's varying inertia makes the crank speed
  fluctuate once and twice per revolution, and the drive wanders slowly: ``omega(theta, t) = omega0 (1 + a1
  sin(theta + p1) + a2 sin(2 theta + p2) + w(t))`` with a1 + a2 + |w| up to ``speed_fluctuation`` (default
  3 %). theta is integrated sample by sample (cumulative sum), so the crank angle of every sample is known.
  An index pulse (2 samples high on bit 0 of the digital word) marks every crank revolution.
* **Ideal-joint acceleration.** A smooth periodic function of the crank angle, written as a Fourier series
  per revolution with its own amplitudes and phases (``|A_h| ~ h^-1.4``, 8 harmonics), scaled with the
  square of the instantaneous speed (inertial accelerations of a linkage scale as omega^2) to a peak of
  ``100 (rpm/277)^2`` m/s^2 — the thesis' order of magnitude.
* **Impacts.** Each revolution, an impact at each of the given crank angles (jitter ``angle_jitter_deg``):
  the contact force is a pulse much shorter than the structure's periods, so the accelerometer records the
  structure's free response — a sum of damped modes ``sum_k B_k (1 - exp(-t/tau_r)) exp(-t/tau_k)
  sin(2 pi f_k t + phi_k)`` with a fast rise (tau_r = 0.08 ms: onset sharper than decay) and decays tau_k of
  1-4 ms. Modes: a follower bending mode at 380-450 Hz (mostly removed by any detector's high-pass), and
  three local modes of the bracket and the sensor mount at 0.9-1.1, 1.25-1.45 and 1.6-1.8 kHz. The impact
  size is the largest |a| of the burst as sampled (before noise), in m/s^2; sizes scatter +-15 % (lognormal)
  about the nominal one, the second impact per revolution being ``second_ratio`` x the first.
* **DAQ.** A 4th-order Butterworth anti-alias low-pass at 1.6 kHz (causal, as real hardware), the
  accelerometer's own sensitivity and offset, 16-bit counts.
* **Disturbances.** White sensor noise (``noise_rms_m_s2``), mains hum at 50 Hz (drifting +-0.05 Hz) with odd
  and even harmonics up to 1 kHz (3rd 30 %, 5th 15 %, ... of the fundamental), slow drift of the zero
  (random walk below 0.2 Hz plus a ramp).

* **Bounce trains** (``train=(k_min, k_max)``). A journal that strikes the sleeve with restitution well
  below 1 does not stop at one contact: it rebounds, the mechanism drives it back against the wall, and it
  strikes again a few ms later — a train of 2-8 contacts (``TRAIN_SPACING_S``: 2-5 ms apart; the rebound
  flight time of a journal leaving the wall at e x the approach speed and pushed back by the mechanism's
  acceleration of ~10^3 m/s^2 over a clearance of ~0.1 mm is ~sqrt(2 x 0.1 mm / 10^3 m/s^2) ~ 0.5 ms to a few
  ms). Each contact is an impulse that rings the *same* structural modes (same frequencies and decays within
  the train; each contact starts its own ringing, with its own phase, added to the ringing of the ones
  before). Amplitudes: either decaying (each contact e = 0.45-0.85 x the one before: restitution bleeds the
  approach speed), or first-smaller-then-larger (half the trains: the first touch is a graze at 0.3-0.6 x the
  train's largest contact, which comes as the 2nd or 3rd, after which the train decays): the mechanism keeps
  pressing the journal into the wall, so a later contact can be harder than the first. One train is **one
  impact**, dated at its first contact; its size is the largest |a| of the whole train as sampled.

Truth: the onset time (of the first contact) and crank angle of every impact, its size, its order in the
revolution (0 first, 1 second) and the noise rms; written in the session's ``/truth`` (clean sessions) and
returned. With trains, ``info["train_contacts"]`` lists each impact's contact onsets (s) and
``info["train_first_size_m_s2"]`` its first contact's nominal size.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

from labrig.drivers.sensors import DigitalChannel, default_sensors
from labrig.session import ChannelSpec, SessionWriter

PERIOD_NS = 244_000
FS = 1e9 / PERIOD_NS
MODES_HZ = ((380.0, 450.0), (900.0, 1100.0), (1250.0, 1450.0), (1600.0, 1800.0))
MODE_WEIGHTS = (0.35, 1.0, 0.8, 0.6)  # relative modal amplitudes (the bracket's 1 kHz mode dominates)
MODE_DECAY_S = ((0.003, 0.006), (0.0015, 0.004), (0.001, 0.003), (0.001, 0.0025))
RISE_S = 0.00008
BURST_S = 0.03
TRAIN_SPACING_S = (0.002, 0.005)  # onset-to-onset spacing of the contacts of a bounce train (s)
TRAIN_DECAY = (0.45, 0.85)  # a decaying train: each contact this x the one before (restitution)
TRAIN_FIRST = (0.3, 0.6)  # a first-smaller train: the first contact this x the largest


@dataclass
class Corpus:
    """One generated record: physical channels, index pulses and the truth."""

    accel_m_s2: np.ndarray
    tach_rpm: np.ndarray
    current_A: np.ndarray
    strain_V: np.ndarray
    index_samples: np.ndarray
    impact_t_s: np.ndarray
    impact_angle_deg: np.ndarray
    impact_size_m_s2: np.ndarray
    impact_order: np.ndarray
    noise_rms_m_s2: float
    speed_rpm: float
    info: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return int(self.accel_m_s2.size)


def _crank(n: int, speed_rpm: float, fluct: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Crank angle (rad, unwrapped) and speed (rpm) of every sample."""
    w0 = speed_rpm * 2 * np.pi / 60.0
    a1, a2 = 0.55 * fluct, 0.25 * fluct
    p1, p2 = rng.uniform(0, 2 * np.pi, 2)
    # slow wander of the drive (random walk, low-passed to ~0.3 Hz), bounded by 0.2 * fluct
    wander = np.cumsum(rng.normal(0.0, 1.0, n))
    sos = signal.butter(2, 0.3, fs=FS, output="sos")
    wander = signal.sosfiltfilt(sos, wander - wander.mean()) if n > 30 else np.zeros(n)
    scale = np.max(np.abs(wander)) if n and np.max(np.abs(wander)) > 0 else 1.0
    wander *= 0.2 * fluct / scale
    theta = np.empty(n)
    omega = np.empty(n)
    th = rng.uniform(0, 2 * np.pi)
    dt = 1.0 / FS
    # the speed depends on the angle: integrate in blocks (the angle changes by < 1e-2 rad per sample)
    step = 256
    for i in range(0, n, step):  # blocks of samples, not single samples
        m = min(step, n - i)
        w = w0 * (1 + a1 * np.sin(th + p1) + a2 * np.sin(2 * th + p2) + wander[i:i + m])
        ths = th + np.cumsum(w) * dt
        # one fixed-point correction with the angle inside the block
        w = w0 * (1 + a1 * np.sin(ths + p1) + a2 * np.sin(2 * ths + p2) + wander[i:i + m])
        ths = th + np.cumsum(w) * dt
        theta[i:i + m] = ths
        omega[i:i + m] = w
        th = ths[-1]
    return theta, omega * 60.0 / (2 * np.pi)


def _modes(rng: np.random.Generator) -> list[tuple[float, float, float, float]]:
    """The structure's modes as one impact finds them: (frequency Hz, decay s, weight, phase rad) per mode."""
    return [(rng.uniform(flo, fhi), rng.uniform(dlo, dhi), wgt * rng.uniform(0.7, 1.3), rng.uniform(0, 2 * np.pi))
            for (flo, fhi), wgt, (dlo, dhi) in zip(MODES_HZ, MODE_WEIGHTS, MODE_DECAY_S)]


def _ring(t: np.ndarray, modes: list[tuple[float, float, float, float]]) -> np.ndarray:
    """The modes' free response to one contact at ``t`` = 0 (zero before)."""
    out = np.zeros_like(t)
    tp = np.maximum(t, 0.0)
    for f, tau, b, phi in modes:
        out += b * (1 - np.exp(-tp / RISE_S)) * np.exp(-tp / tau) * np.sin(2 * np.pi * f * tp + phi)
    return np.where(t >= 0, out, 0.0)


def _burst(t: np.ndarray, rng: np.random.Generator, train: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One impact's structural response at times ``t`` after its (first) onset, and its contacts' onsets (s).

    Without ``train`` one contact; with ``train=(k_min, k_max)`` a bounce train of k_min..k_max contacts
    (module docstring): the contacts ring the same modes (each with its own phases), amplitudes decaying or
    first-smaller-then-larger. The contacts: array (2, k) of onsets (s) and amplitudes (relative to the
    largest)."""
    modes = _modes(rng)
    if train is None:
        return _ring(t, modes), np.array([[0.0], [1.0]])
    k = int(rng.integers(train[0], train[1] + 1))
    onsets = np.concatenate(([0.0], np.cumsum(rng.uniform(*TRAIN_SPACING_S, k - 1))))
    if rng.uniform() < 0.5:  # first smaller: a graze, rising to the hardest contact as the 2nd or 3rd
        top = int(rng.integers(1, min(2, k - 1) + 1))
        rise = np.linspace(rng.uniform(*TRAIN_FIRST), 1.0, top + 1)
        amps = np.concatenate((rise, np.cumprod(rng.uniform(*TRAIN_DECAY, k - 1 - top))))
    else:  # decaying: restitution bleeds the approach speed contact by contact
        amps = np.cumprod(np.concatenate(([1.0], rng.uniform(*TRAIN_DECAY, k - 1))))
    out = np.zeros_like(t)
    for j, (on, amp) in enumerate(zip(onsets, amps)):  # a few contacts per train
        phased = modes if j == 0 else [(f, tau, b, rng.uniform(0, 2 * np.pi)) for f, tau, b, _ in modes]
        out += amp * _ring(t - on, phased)
    return out, np.stack((onsets, amps / amps.max()))


def generate(duration_s: float, speed_rpm: float, *, impact_angles_deg: tuple[float, ...] = (95.0, 250.0),
             impact_size_m_s2: float = 150.0, second_ratio: float = 0.5, size_spread: float = 0.15,
             size_range_m_s2: tuple[float, float] | None = None, angle_jitter_deg: float = 1.5,
             noise_rms_m_s2: float = 2.0, hum_m_s2: float = 3.0, drift_m_s2: float = 2.0,
             speed_fluctuation: float = 0.03, train: tuple[int, int] | None = None, seed: int = 0) -> Corpus:
    """Generate a record of the rig of this module (see the module docstring).

    ``impact_angles_deg`` empty: ideal joints (no impact). ``size_range_m_s2`` (lo, hi): sizes drawn
    log-uniformly in that range instead of ``impact_size_m_s2`` (for recall against size / noise).
    ``train`` (k_min, k_max): every impact a bounce train of k_min..k_max contacts (2 <= k_min <= k_max <= 8),
    dated at its first contact; ``info["train_contacts"]``: per impact, its contacts' onsets (s, absolute)
    and ``info["train_first_size_m_s2"]`` the first contact's nominal size (the train's size x the first
    contact's relative amplitude).
    """
    if train is not None and not 2 <= train[0] <= train[1] <= 8:
        raise ValueError(f"train must be (k_min, k_max) with 2 <= k_min <= k_max <= 8, got {train}")
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * FS))
    t = np.arange(n) / FS
    theta, rpm = _crank(n, speed_rpm, speed_fluctuation, rng)
    # ideal-joint acceleration: Fourier series in the crank angle, scaled with omega^2
    h = np.arange(1, 9)
    amp = h ** -1.4 * rng.uniform(0.7, 1.3, h.size)
    ph = rng.uniform(0, 2 * np.pi, h.size)
    grid = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    shape_peak = np.abs((amp[:, None] * np.cos(h[:, None] * grid + ph[:, None])).sum(0)).max()
    smooth = (amp[:, None] * np.cos(h[:, None] * theta[None, :] + ph[:, None])).sum(0)
    accel = smooth * (100.0 / shape_peak) * (rpm / 277.0) ** 2
    # impacts at crank angles: onset times by interpolation of the (monotonic) crank angle
    impacts_t, impacts_ang, impacts_size, impacts_order = [], [], [], []
    burst = np.zeros(n)
    if impact_angles_deg and n:
        k0, k1 = int(np.floor(theta[0] / (2 * np.pi))), int(np.floor(theta[-1] / (2 * np.pi)))
        revs = np.arange(k0, k1 + 1)
        for order, ang in enumerate(impact_angles_deg):  # one or two impacts per revolution
            target = 2 * np.pi * revs + np.radians(ang + rng.normal(0, angle_jitter_deg, revs.size))
            ok = (target > theta[0] + 0.05) & (target < theta[-1] - 0.05)
            target = target[ok]
            t_on = np.interp(target, theta, t)
            if size_range_m_s2 is not None:
                lo, hi = size_range_m_s2
                size = np.exp(rng.uniform(np.log(lo), np.log(hi), t_on.size))
            else:
                size = impact_size_m_s2 * (second_ratio if order else 1.0) * np.exp(rng.normal(0, size_spread, t_on.size))
            impacts_t.append(t_on)
            impacts_ang.append(np.degrees(np.mod(target, 2 * np.pi)))
            impacts_size.append(size)
            impacts_order.append(np.full(t_on.size, order))
    if impacts_t:
        imp_t = np.concatenate(impacts_t)
        order_idx = np.argsort(imp_t)
        imp_t = imp_t[order_idx]
        imp_ang = np.concatenate(impacts_ang)[order_idx]
        imp_size = np.concatenate(impacts_size)[order_idx]
        imp_order = np.concatenate(impacts_order)[order_idx]
        L = int(BURST_S * FS)
        sos_aa = signal.butter(4, 1600.0, fs=FS, output="sos")
        measured = np.empty(imp_t.size)
        contacts = []
        if train is not None:
            L += int(np.ceil(TRAIN_SPACING_S[1] * (train[1] - 1) * FS))
        for i, (t0, size) in enumerate(zip(imp_t, imp_size)):  # one burst per impact (events, not samples)
            first = int(np.ceil(t0 * FS))
            idx = np.arange(first, min(first + L, n))
            b, on = _burst(idx / FS - t0, rng, train)
            contacts.append(on)
            b = signal.sosfilt(sos_aa, b)  # the DAQ's anti-alias filter acts on the burst like on all else
            peak = np.abs(b).max() if b.size else 1.0
            b *= size / peak  # the size is the burst's largest sampled |a|
            measured[i] = size
            burst[idx] += b
        impacts_t, impacts_ang, impacts_size, impacts_order = imp_t, imp_ang, measured, imp_order
    else:
        contacts = []
        impacts_t = impacts_ang = impacts_size = np.zeros(0)
        impacts_order = np.zeros(0, dtype=np.int64)
    # the smooth curve, hum and drift pass the anti-alias filter too (causal; applied to the sum)
    f_mains = 50.0 + 0.05 * np.sin(2 * np.pi * 0.02 * t + rng.uniform(0, 6.3))
    phase = 2 * np.pi * np.cumsum(f_mains) / FS
    hum = np.zeros(n)
    for k, rel in ((1, 1.0), (2, 0.1), (3, 0.3), (4, 0.05), (5, 0.15), (7, 0.08), (9, 0.04), (11, 0.02),
                   (13, 0.01), (15, 0.006), (17, 0.004), (19, 0.003)):
        hum += hum_m_s2 * rel * np.sin(k * phase + rng.uniform(0, 2 * np.pi))
    walk = np.cumsum(rng.normal(0, 1.0, n))
    if n > 30:
        walk = signal.sosfiltfilt(signal.butter(1, 0.2, fs=FS, output="sos"), walk - walk.mean())
        walk *= drift_m_s2 / max(np.abs(walk).max(), 1e-12)
    drift = walk + 0.5 * drift_m_s2 * t / max(duration_s, 1e-9)
    accel = signal.sosfilt(signal.butter(4, 1600.0, fs=FS, output="sos"), accel + hum + drift) + burst
    accel += rng.normal(0.0, noise_rms_m_s2, n)
    # index pulses: first sample at/after each crossing of 2 pi k
    ks = np.arange(int(np.ceil(theta[0] / (2 * np.pi))), int(np.floor(theta[-1] / (2 * np.pi))) + 1)
    index = np.searchsorted(theta, 2 * np.pi * ks)
    index = index[index < n - 2]
    tach = rpm + rng.normal(0, 0.5, n)
    current = 1.5 + 0.8 * np.sin(theta + 0.4) + 0.3 * np.sin(2 * theta) + rng.normal(0, 0.02, n)
    strain = 0.05 * np.sin(theta + 1.0) + rng.normal(0, 0.003, n)
    return Corpus(accel, tach, current, strain, index.astype(np.int64), np.asarray(impacts_t, float),
                  np.asarray(impacts_ang, float), np.asarray(impacts_size, float),
                  np.asarray(impacts_order, np.int64), float(noise_rms_m_s2), float(speed_rpm),
                  {"impact_angles_deg": list(impact_angles_deg), "second_ratio": second_ratio, "seed": seed,
                   "train": train,
                   "train_contacts": [t0 + c[0] for t0, c in zip(impacts_t, contacts)] if train is not None else [],
                   "train_first_size_m_s2": np.array([sz * c[1][0] for sz, c in zip(impacts_size, contacts)])
                   if train is not None else np.zeros(0)})


def channel_specs() -> list[ChannelSpec]:
    """The channels of the rig's DAQ (labrig's default sensors: their calibrations make the counts)."""
    sensors = default_sensors()
    specs = [ChannelSpec(**sensors[name].describe(), raw_dtype="uint16")
             for name in ("accel", "tach", "current", "strain_bridge")]
    specs.append(ChannelSpec(**DigitalChannel().describe(), raw_dtype="uint16"))
    return specs


def counts(corpus: Corpus) -> np.ndarray:
    """Raw uint16 counts (n, 5) of the record, as the DAQ would send them."""
    sensors = default_sensors()
    cols = [sensors["accel"].to_counts(corpus.accel_m_s2), sensors["tach"].to_counts(corpus.tach_rpm),
            sensors["current"].to_counts(corpus.current_A), sensors["strain_bridge"].to_counts(corpus.strain_V)]
    digital = np.zeros(corpus.n_samples, dtype=np.uint16)
    digital[corpus.index_samples] = 1
    digital[np.minimum(corpus.index_samples + 1, corpus.n_samples - 1)] = 1  # a 2-sample pulse
    return np.column_stack([np.asarray(c, dtype=np.uint16) for c in cols] + [digital])


def write_session(corpus: Corpus, path: str | Path, *, clearance_mm: float = 1.0,
                  coupler: str = "steel-5mm") -> Path:
    """Write the record as a labrig session (session writer; index pulses as events; truth in /truth)."""
    path = Path(path)
    raw = counts(corpus)
    rising = np.flatnonzero((raw[1:, 4] & 1) & ~(raw[:-1, 4] & 1)) + 1
    with SessionWriter(path, channel_specs(), conditions={"speed_rpm": corpus.speed_rpm, "clearance_mm": clearance_mm,
                                                          "coupler": coupler},
                       notes="independent test corpus (tests/independent_signals.py)", journal=False) as w:
        w.append(0, raw)
        w.add_events("crank_index", rising)
        w.write_truth({"impact_t_s": corpus.impact_t_s, "impact_crank_angle_deg": corpus.impact_angle_deg,
                       "impact_size_m_s2": corpus.impact_size_m_s2, "impact_order": corpus.impact_order},
                      {"noise_rms_m_s2": corpus.noise_rms_m_s2, "generator": "tests/independent_signals.py"})
    return path


def frame_loss_byte_probability(frame_loss: float, samples_per_frame: int = 32, n_channels: int = 5) -> float:
    """Per-byte probability of damage (half bit flips, half lost bytes) that loses ``frame_loss`` of the
    data frames: a frame dies if any of its bytes is hit. Frame bytes: samples x channels x 2 + 13 bytes of
    header and CRC + COBS overhead + the delimiter (docs/protocol.md)."""
    nbytes = samples_per_frame * n_channels * 2 + 13 + 2 + 1
    return float(1.0 - (1.0 - frame_loss) ** (1.0 / nbytes))


def reacquire(clean: str | Path, output: str | Path, *, frame_loss: float, seed: int = 1) -> Path:
    """Re-acquire a clean session through the wire protocol with a link that damages ``frame_loss`` of the
    frames (replay:// device -> COBS/CRC frames -> byte flips and drops -> decoder -> acquisition)."""
    from labrig.replay import replay_to

    p = frame_loss_byte_probability(frame_loss)
    replay_to(clean, output, rate="max", corrupt=p / 2, drop=p / 2, seed=seed, handle_signals=False)
    return Path(output)


# ------------------------------------------------------------------------------------------ scoring
def match(detected_t_s: np.ndarray, true_t_s: np.ndarray, tolerance_s: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching of detections to true impacts within ``tolerance_s``, closest pairs first.

    Returns (matched flag per detection, matched flag per true impact). Written here, not taken from
    labrig.analysis, so the scorer shares nothing with what it scores."""
    det = np.asarray(detected_t_s, dtype=float)
    tru = np.asarray(true_t_s, dtype=float)
    d_ok = np.zeros(det.size, dtype=bool)
    t_ok = np.zeros(tru.size, dtype=bool)
    if det.size == 0 or tru.size == 0:
        return d_ok, t_ok
    dist = np.abs(det[:, None] - tru[None, :]) if det.size * tru.size <= 4_000_000 else None
    if dist is None:  # large records: only the neighbours in time
        order = np.argsort(tru)
        pos = np.clip(np.searchsorted(tru[order], det), 1, tru.size - 1)
        cand = np.stack((order[pos - 1], order[pos]), axis=1)
        pairs = [(abs(det[i] - tru[j]), i, j) for i in range(det.size) for j in cand[i]]  # events, not samples
    else:
        i_idx, j_idx = np.nonzero(dist <= tolerance_s)
        pairs = list(zip(dist[i_idx, j_idx], i_idx, j_idx))
    for dt, i, j in sorted(pairs):
        if dt <= tolerance_s and not d_ok[i] and not t_ok[j]:
            d_ok[i] = t_ok[j] = True
    return d_ok, t_ok


def score(analysis, corpus: Corpus, *, min_size_over_noise: float = 10.0, tolerance_s: float = 0.003) -> dict:
    """Score a ``SessionAnalysis`` of a corpus session against the corpus truth.

    True impacts whose burst (onset to 3 ms after) touches a gap or its guard band (the analysis reports
    those slots unknown: no burst is reported whose onset, peak or envelope maximum lies there) and within the
    analysis' edge guard of the record's ends are left out. Precision: detections matching a true impact
    (any, left out or not) / detections.
    Recall: over the true impacts of size >= ``min_size_over_noise`` x the noise rms (``recall``) and over all
    (``recall_all``). Bounce trains: ``late`` counts the false detections that lie within the contacts of a
    train whose first contact is below ``min_size_over_noise`` x the noise and that no detection dated (a
    train dated at a later contact because its first one is hidden in the noise); ``precision_late_ok``
    counts those as found. ``precision`` counts them false. ``recall_onset_visible``: recall over the impacts
    whose onset — a train's first contact — is >= ``min_size_over_noise`` x the noise."""
    fs = analysis.fs
    s = np.round(corpus.impact_t_s * fs)
    keep = (s >= analysis.params.edge_guard_s * fs) & (s < analysis.n_samples - analysis.params.edge_guard_s * fs)
    g = analysis.quality["gap_guard_s"] * fs
    lag = 0.003 * fs  # a burst's peak and envelope maximum follow its onset by up to ~3 ms
    for first, count in analysis.quality["gaps"]:  # loop over gaps: an impact whose burst a masked zone touches
        keep &= ~((s + lag >= first - g) & (s < first + count + g))  # is unknown to the detector
    t_true = corpus.impact_t_s[keep]
    big = corpus.impact_size_m_s2[keep] >= min_size_over_noise * corpus.noise_rms_m_s2
    d_ok, t_ok = match(analysis.impacts.t_s, t_true, tolerance_s)
    # a detection of an impact the score leaves out (unknown, at an edge) is no false one
    d_ok |= match(analysis.impacts.t_s, corpus.impact_t_s, tolerance_s)[0]
    n_det = int(d_ok.size)
    # bounce trains: a detection inside the contacts of a train that no detection dated at its first contact,
    # where that first contact is below ``min_size_over_noise`` x the noise (hidden in it), is that train
    # dated late at a later contact: counted apart (``late``), still false in ``precision``
    late = np.zeros(n_det, dtype=bool)
    if corpus.info.get("train") and n_det:
        _, hit = match(analysis.impacts.t_s, corpus.impact_t_s, tolerance_s)
        hidden = ~hit & (corpus.info["train_first_size_m_s2"] < min_size_over_noise * corpus.noise_rms_m_s2)
        for j in np.flatnonzero(hidden):  # loop over the hidden-onset trains (events)
            on = corpus.info["train_contacts"][j]
            late |= ~d_ok & (analysis.impacts.t_s >= on[0]) & (analysis.impacts.t_s <= on[-1] + tolerance_s)
    # recall over the impacts whose onset (a train's first contact) is >= min_size_over_noise x the noise
    first = corpus.info["train_first_size_m_s2"][keep] if corpus.info.get("train") else corpus.impact_size_m_s2[keep]
    visible = first >= min_size_over_noise * corpus.noise_rms_m_s2
    return {
        "recall_onset_visible": float(t_ok[visible].mean()) if visible.any() else float("nan"),
        "late": int(late.sum()),
        "precision_late_ok": float((d_ok | late).mean()) if n_det else (1.0 if t_true.size == 0 else 0.0),
        "precision": float(d_ok.mean()) if n_det else (1.0 if t_true.size == 0 else 0.0),
        "recall": float(t_ok[big].mean()) if big.any() else float("nan"),
        "recall_all": float(t_ok.mean()) if t_ok.size else float("nan"),
        "n_true": int(t_true.size), "n_true_big": int(big.sum()), "n_detected": n_det,
        "false": int((~d_ok).sum()), "n_revolutions": int(analysis.crank["n_revolutions"]),
        # revolutions analysed over the complete revolutions the record really has (its own index pulses)
        "revolutions_kept": int(analysis.crank["n_revolutions"]) / max(int(corpus.index_samples.size) - 1, 1),
        "matched_true": t_ok, "sizes": corpus.impact_size_m_s2[keep],
    }
