"""The measurement chain as the model and the simulated devices apply it: the accelerometer and DAQ's anti-alias
low-pass on one periodic revolution, zero-phase or causal (minimum phase), and the ring-down that separates two
contact episodes (docs/model.md §D11, §D12).

Split from :mod:`labrig.analysis.model.response` (which re-exports every name here).
"""
from __future__ import annotations

import functools

import numpy as np

from labrig.errors import UsageError
from labrig.rig import DAQ_BANDWIDTH_HZ, SAMPLE_PERIOD_S

#: a contact episode ends when the chain's response to a contact's onset has rung down to this fraction of its
#: peak envelope before the next contact starts (docs/model.md §D11): -20 dB, i.e. a next contact of comparable
#: size stands out of the ringing of the one before by 10 x: a burst of its own in the record
EPISODE_RINGDOWN_LEVEL = 0.1
#: phase of the measurement chain's low-pass (:func:`lowpass_periodic`): ``"zero"`` (the gain alone, the
#: pre-identification model's chain) or ``"minimum"`` (the same gain, causal: the identified rig's chain,
#: docs/model.md §D12)
CHAIN_PHASES = ("zero", "minimum")
#: stop-band floor of the minimum-phase chain (gain): the 16-bit ADC's resolution, 2^-16 (-96 dB); the ring-down
#: after a contact grows slowly with the stop band's depth (900 Hz: 5.9 / 7.3 / 8.6 ms at -60 / -96 / -120 dB)
CHAIN_STOPBAND = 2.0 ** -16


def lowpass_periodic(values: np.ndarray, cutoff_harmonic: float, phase: str = "zero") -> np.ndarray:
    """Low-pass of one period of a periodic signal: harmonics above ``cutoff_harmonic`` removed, raised-cosine
    roll-off from 0.8 of it. The DAQ's anti-alias stage as the simulator and the model apply it.

    ``phase`` (:data:`CHAIN_PHASES`): ``"zero"`` applies the gain alone (a zero-phase filter: it rings before an
    impulse as much as after it, which no physical chain does); ``"minimum"`` the same gain with its minimum
    phase (:func:`minimum_phase_gain`): a causal filter, as an analogue anti-alias stage is. The signal must run
    forward in time along its axis for ``"minimum"``.

    >>> x = np.zeros(4096); x[100] = 1.0
    >>> y = lowpass_periodic(x, 500.0, phase="minimum")
    >>> bool(np.abs(y[:100]).max() < 1e-3 * np.abs(y).max()), int(np.argmax(np.abs(y))) > 100
    (True, True)
    >>> z = lowpass_periodic(x, 500.0)
    >>> bool(np.allclose(np.abs(np.fft.rfft(y)), np.maximum(np.abs(np.fft.rfft(z)), CHAIN_STOPBAND), atol=1e-9))
    True
    """
    if phase not in CHAIN_PHASES:
        raise UsageError(f"the chain's phase must be one of {', '.join(CHAIN_PHASES)}, not {phase!r}")
    n = np.shape(values)[0]
    gain = _raised_cosine_gain(n, cutoff_harmonic)
    if phase == "minimum":
        gain = minimum_phase_gain(gain, n)
    spectrum = np.fft.rfft(values, axis=0)
    return np.fft.irfft(spectrum * gain.reshape((-1,) + (1,) * (spectrum.ndim - 1)), n=n, axis=0)


def _raised_cosine_gain(n: int, cutoff_harmonic: float) -> np.ndarray:
    """The chain's gain at harmonics 0 .. n // 2 of the period: 1 up to 0.8 x the cut-off, 0 from it."""
    k = np.arange(n // 2 + 1)
    taper = np.clip((cutoff_harmonic - k) / max(0.2 * cutoff_harmonic, 1e-9), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * taper)


def minimum_phase_gain(gain: np.ndarray, n: int, floor: float = CHAIN_STOPBAND) -> np.ndarray:
    """The minimum-phase frequency response (complex, harmonics 0 .. n // 2) with magnitude ``gain`` (floored at
    ``floor``): the causal filter of that gain whose response comes as early as any can (the folded real cepstrum,
    exp of the one-sided log spectrum). ``floor`` bounds the stop band's depth (log 0 is undefined); the
    default is the 16-bit ADC's resolution, below which no stop band is seen (:data:`CHAIN_STOPBAND`).

    >>> h = minimum_phase_gain(np.array([1.0, 1.0, 0.5, 0.0, 0.0]), 8)
    >>> np.round(np.abs(h), 6).tolist()[:3]
    [1.0, 1.0, 0.5]
    """
    cep = np.fft.irfft(np.log(np.maximum(np.asarray(gain, dtype=float), floor)), n=n)
    fold = np.zeros(n)
    half = (n + 1) // 2
    fold[0] = cep[0]
    fold[1:half] = 2.0 * cep[1:half]
    if n % 2 == 0:
        fold[n // 2] = cep[n // 2]
    return np.exp(np.fft.rfft(fold))


def daq_view(accel: np.ndarray, speed_rpm: float, sample_period_s: float = SAMPLE_PERIOD_S,
             bandwidth_hz: float = DAQ_BANDWIDTH_HZ, phase: str = "zero") -> np.ndarray:
    """``follower_accel_m_s2`` as the acquisition records it: the DAQ's anti-alias low-pass at ``bandwidth_hz``
    (default labrig.rig.DAQ_BANDWIDTH_HZ = 0.4 fs, ~1.6 kHz at 4098 Hz; zero-phase, raised-cosine roll-off from
    0.8 of the cutoff), applied to the periodic revolution at constant speed — the same filter
    drivers/simulator.py applies. Use it to compare with measured peaks. ``sample_period_s`` is kept for
    callers that pass it; the cut-off is ``bandwidth_hz``; ``phase`` the chain's (:func:`lowpass_periodic`; for
    ``"minimum"`` the revolution must run forward in time: a clockwise cycle through :func:`in_rotation_sense`)."""
    if not bandwidth_hz > 0:
        raise UsageError(f"the DAQ bandwidth must be > 0 Hz, got {bandwidth_hz}")
    period = 60.0 / speed_rpm
    return lowpass_periodic(accel, bandwidth_hz * period, phase)  # cutoff in harmonics of the crank frequency


@functools.lru_cache(maxsize=16)
def episode_gap_s(bandwidth_hz: float, level: float | None = None, phase: str = "zero") -> float:
    """The gap that separates two contact episodes (s): how long the measurement chain's response to one
    contact (an impulse through the raised-cosine low-pass of :func:`daq_view` at ``bandwidth_hz``, of phase
    ``phase``) stays above ``level`` x its peak envelope after the peak. A contact that follows sooner lands in
    the ringing of the one before: the record shows the two as one burst (docs/model.md §D11, §D12). A causal
    chain rings after the contact only, so longer than a zero-phase one of the same gain.

    >>> round(episode_gap_s(900.0) * 1e3, 1), round(episode_gap_s(1639.0) * 1e3, 1)
    (3.2, 1.8)
    >>> round(episode_gap_s(900.0, phase="minimum") * 1e3, 1), round(episode_gap_s(1639.0, phase="minimum") * 1e3, 1)
    (7.3, 4.0)
    """
    from scipy.signal import hilbert

    level = EPISODE_RINGDOWN_LEVEL if level is None else level
    if not bandwidth_hz > 0 or not 0 < level < 1:
        raise UsageError(f"episode_gap_s needs bandwidth_hz > 0 and 0 < level < 1, got {bandwidth_hz}, {level}")
    n, window_s = 1 << 16, 1.0   # a 1 s periodic window, 15 µs resolution
    pulse = np.zeros(n)
    pulse[n // 2] = 1.0
    env = np.abs(hilbert(lowpass_periodic(pulse, bandwidth_hz * window_s, phase)))
    above = np.flatnonzero(env > level * env.max())
    return float((above.max() - int(np.argmax(env))) * window_s / n)
