"""Strain-gauge bridge output (amplified volts) to microstrain, tare, shunt calibration, per-revolution strain.

The rig's coupler carries two gauges on opposite faces in a half bridge for bending (thesis §4.1, Fig. 26b):
one gauge in tension (R_G + dR), one in compression (R_G - dR), in adjacent arms; the other half of the
bridge is completion resistors. The amplifier (gain G) feeds the ADC.

Conventions
-----------
``V_r = (V_out - V_out,unstrained) / (G * V_EX)`` is the voltage ratio at the bridge. The sign is chosen so that
tensile strain gives positive ``V_r`` (and positive microstrain, as in the thesis' plots). The formulas below
are those of National Instruments, "Measuring Strain with Strain Gages" (NI white paper / tutorial 3642,
bridge types quarter I, half I/II, full I), which are written for the opposite sign, ``V_r,NI = -V_r``;
substituting gives the forms used here. Vishay Micro-Measurements Tech Note TN-507-1 ("Errors due to
Wheatstone bridge nonlinearity") gives the same nonlinearity terms. With ``GF`` gauge factor, ``nu``
Poisson's ratio, ``R_L`` lead resistance (per wire), ``R_G`` gauge resistance, ``r = R_L / R_G``:

=================  ==========================================================  ===========================
bridge             exact (nonlinear)                                           linearised
=================  ==========================================================  ===========================
quarter (3-wire)   eps = 4 V_r (1 + r) / (GF (1 - 2 V_r))                      eps = 4 V_r (1 + r) / GF
half-axial         eps = 4 V_r (1 + r) / (GF ((1 + nu) - 2 V_r (1 - nu)))       eps = 4 V_r (1 + r) / (GF (1 + nu))
half-bending       eps = 2 V_r (1 + r) / GF   (exact: the bridge is linear)     same
full-bending       eps = V_r / GF              (exact; remote-sensed excitation) same
=================  ==========================================================  ===========================

The lead term ``(1 + R_L/R_G)`` is the desensitisation of a 3-wire quarter bridge / a half bridge whose gauges
see one lead resistance each in series (NI). Full bridges assume the excitation is sensed at the bridge, so lead
resistance has no effect (NI's full-bridge formulas carry no lead term).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from labrig.analysis.signals.cycles import FS, CrankAngle, per_revolution_reduce
from labrig.errors import AnalysisError, UsageError

BRIDGES = ("quarter", "half-axial", "half-bending", "full-bending")


@dataclass(frozen=True)
class BridgeConfig:
    """Strain bridge and amplifier.

    Attributes
    ----------
    bridge : {"quarter", "half-axial", "half-bending", "full-bending"}
        The rig uses "half-bending" (thesis §4.1).
    excitation_V : float        bridge excitation (V)
    gain : float                amplifier gain (V/V)
    gauge_factor : float        gauge factor GF (-), typically 2.0-2.1 for foil gauges
    gauge_resistance_ohm : float nominal gauge resistance R_G (ohm)
    lead_resistance_ohm : float  resistance of one lead wire R_L (ohm)
    poisson_ratio : float        Poisson's ratio of the specimen (half-axial only)
    """

    bridge: str = "half-bending"
    excitation_V: float = 5.0
    gain: float = 1000.0
    gauge_factor: float = 2.0
    gauge_resistance_ohm: float = 350.0
    lead_resistance_ohm: float = 0.0
    poisson_ratio: float = 0.3

    def __post_init__(self) -> None:
        if self.bridge not in BRIDGES:
            raise UsageError(f"unknown bridge '{self.bridge}'; use one of {', '.join(BRIDGES)}")
        for name in ("excitation_V", "gain", "gauge_factor", "gauge_resistance_ohm"):
            if not getattr(self, name) > 0:
                raise UsageError(f"BridgeConfig.{name} must be positive, got {getattr(self, name)}")
        if self.lead_resistance_ohm < 0:
            raise UsageError("BridgeConfig.lead_resistance_ohm must be >= 0")

    @classmethod
    def from_calibration(cls, calibration: dict) -> "BridgeConfig":
        """The bridge of a ``strain_bridge`` channel's recorded calibration (its bridge keys; others ignored,
        missing ones take the defaults). Raises UsageError for values a bridge cannot have."""
        keys = ("bridge", "excitation_V", "gain", "gauge_factor", "gauge_resistance_ohm", "lead_resistance_ohm",
                "poisson_ratio")
        try:
            return cls(**{k: calibration[k] for k in keys if k in calibration})
        except TypeError as exc:
            raise UsageError(f"bad bridge constants: {exc}") from None

    @property
    def lead_factor(self) -> float:
        """Lead-wire desensitisation correction (1 + R_L / R_G) (1 for full bridges)."""
        if self.bridge == "full-bending":
            return 1.0
        return 1.0 + self.lead_resistance_ohm / self.gauge_resistance_ohm


def _ratio(v_out: np.ndarray, cfg: BridgeConfig, zero_V: float) -> np.ndarray:
    return (np.asarray(v_out, dtype=float) - zero_V) / (cfg.gain * cfg.excitation_V)


def volts_to_microstrain(v_out: np.ndarray, cfg: BridgeConfig = BridgeConfig(), *, linear: bool = False,
                         zero_V: float = 0.0) -> np.ndarray:
    """Amplifier output voltage to strain (microstrain, tension positive).

    Parameters
    ----------
    v_out : array
        Amplifier output (V).
    cfg : BridgeConfig
    linear : bool
        Use the linearised formula (small-signal) instead of the exact one.
    zero_V : float
        Output at zero strain (V), from :func:`tare`.

    Returns
    -------
    ndarray
        Strain (microstrain). See the module docstring for the formulas and references.

    Examples
    --------
    The rig's half-bending bridge (5 V excitation, gain 1000, GF 2): 1 V out is 200 µε.

    >>> volts_to_microstrain(np.array([0.0, 1.0]))
    array([  0., 200.])
    >>> round(float(volts_to_microstrain(1.0, BridgeConfig(bridge="quarter"))), 2)  # exact, not linearised
    400.16
    """
    vr = _ratio(v_out, cfg, zero_V)
    gf, lf, nu = cfg.gauge_factor, cfg.lead_factor, cfg.poisson_ratio
    if cfg.bridge == "quarter":
        eps = 4.0 * vr * lf / (gf * (1.0 if linear else (1.0 - 2.0 * vr)))
    elif cfg.bridge == "half-axial":
        eps = 4.0 * vr * lf / (gf * ((1.0 + nu) - (0.0 if linear else 2.0 * vr * (1.0 - nu))))
    elif cfg.bridge == "half-bending":
        eps = 2.0 * vr * lf / gf
    else:  # full-bending
        eps = vr / gf
    return eps * 1e6


def microstrain_to_volts(strain_microstrain: np.ndarray, cfg: BridgeConfig = BridgeConfig(), *,
                         linear: bool = False, zero_V: float = 0.0) -> np.ndarray:
    """Exact (or linearised) inverse of :func:`volts_to_microstrain`: strain (microstrain) to output (V).

    Exact forward bridge equations (``x = GF * eps``):
    quarter ``V_r = x / (4 (1 + r) + 2 x)``; half-axial ``V_r = x (1 + nu) / (4 (1 + r) + 2 x (1 - nu))``;
    half-bending ``V_r = x / (2 (1 + r))``; full-bending ``V_r = x``.

    >>> round(float(microstrain_to_volts(200.0)), 12)
    1.0
    """
    x = cfg.gauge_factor * np.asarray(strain_microstrain, dtype=float) * 1e-6
    lf, nu = cfg.lead_factor, cfg.poisson_ratio
    if cfg.bridge == "quarter":
        vr = x / (4.0 * lf + (0.0 if linear else 2.0 * x))
    elif cfg.bridge == "half-axial":
        vr = x * (1.0 + nu) / (4.0 * lf + (0.0 if linear else 2.0 * x * (1.0 - nu)))
    elif cfg.bridge == "half-bending":
        vr = x / (2.0 * lf)
    else:
        vr = x
    return zero_V + vr * cfg.gain * cfg.excitation_V


def tare(v_out: np.ndarray, *, window: tuple[int, int] | None = None, crank: CrankAngle | None = None,
         sample_offset: int = 0, statistic: str = "mean") -> float:
    """Zero (unstrained) output voltage.

    Parameters
    ----------
    v_out : array
        Amplifier output (V) of samples ``sample_offset ...``.
    window : (start, stop), optional
        Absolute sample window of the zero measurement (e.g. recorded with the rig at rest).
    crank : CrankAngle, optional
        Without a window: the mean over the first complete revolution (index pulse to index pulse). For a
        coupler whose bending strain has zero mean over a revolution this is the static zero.
    statistic : {"mean", "median"}

    Returns
    -------
    float
        Zero voltage (V) to pass as ``zero_V``.
    """
    v = np.asarray(v_out, dtype=float)
    if window is not None:
        a, b = window[0] - sample_offset, window[1] - sample_offset
        if not 0 <= a < b <= v.size:
            raise AnalysisError(f"tare window {window} is outside the samples [{sample_offset}, {sample_offset + v.size})")
        seg = v[a:b]
    elif crank is not None:
        p = crank.index_samples - sample_offset
        p = p[(p >= 0) & (p <= v.size)]
        if p.size < 2:
            raise AnalysisError("tare from the first revolution needs two index pulses inside the samples")
        seg = v[p[0]:p[1]]
    else:
        raise UsageError("tare needs a sample window or a crank angle (first revolution)")
    return float(np.median(seg) if statistic == "median" else np.mean(seg))


def shunt_ratio(cfg: BridgeConfig, shunt_ohm: float) -> float:
    """Bridge voltage ratio V_r (tension-positive) produced by shunting the active (tension) gauge at zero strain.

    The shunt sits across the gauge at the gauge (lead resistance in series with the shunted arm), which
    lowers the arm's resistance and simulates compression, so the result is negative. Computed from the arm
    resistances (no small-signal approximation), cf. Vishay TN-514 "Shunt Calibration of Strain Gage
    Instrumentation".

    >>> round(shunt_ratio(BridgeConfig(), 100e3), 7)  # 100 kΩ across a 350 Ω gauge
    -0.0008735
    """
    rg, rl = cfg.gauge_resistance_ohm, cfg.lead_resistance_ohm
    if not shunt_ohm > 0:
        raise UsageError("shunt resistance must be positive")
    shunted = rg * shunt_ohm / (rg + shunt_ohm)
    if cfg.bridge == "full-bending":
        rl = 0.0
    # active gauge arm R4 (top right), its neighbour R3 (a second gauge or completion), completion half R1 = R2
    r4 = shunted + rl
    r3 = rg + rl
    # tension-positive convention: V_r = R4/(R3+R4) - 1/2 (the other half of the bridge stays balanced at 1/2:
    # completion resistors, or for the full bridge the two unshunted gauges at zero strain)
    return float(r4 / (r3 + r4) - 0.5)


@dataclass(frozen=True)
class ShuntCalibration:
    """Result of a shunt calibration.

    ``factor`` multiplies strains computed with the nominal configuration (expected / measured step).
    """

    factor: float
    expected_step_V: float
    measured_step_V: float
    simulated_microstrain: float


def measure_step(v_out: np.ndarray, before: tuple[int, int], after: tuple[int, int], *, sample_offset: int = 0) -> float:
    """Step size (V) between two windows (absolute samples): median(after) - median(before)."""
    v = np.asarray(v_out, dtype=float)
    a = slice(before[0] - sample_offset, before[1] - sample_offset)
    b = slice(after[0] - sample_offset, after[1] - sample_offset)
    if v[a].size == 0 or v[b].size == 0:
        raise AnalysisError("shunt step windows are empty or outside the samples")
    return float(np.median(v[b]) - np.median(v[a]))


def shunt_calibration_factor(cfg: BridgeConfig, shunt_ohm: float, measured_step_V: float) -> ShuntCalibration:
    """Correction factor from a shunt calibration step.

    Parameters
    ----------
    cfg : BridgeConfig
        Nominal configuration (gain, excitation, gauge factor...).
    shunt_ohm : float
        Shunt resistor across the tension gauge (ohm).
    measured_step_V : float
        Measured output change when the shunt is switched in (V), e.g. from :func:`measure_step`.

    Returns
    -------
    ShuntCalibration
        ``factor = expected_step / measured_step`` where the expected step is ``G * V_EX * V_r,shunt`` of the
        nominal bridge; ``simulated_microstrain`` is what the nominal conversion reads for the expected step.
        Multiply converted strains by ``factor`` (it absorbs gain, excitation and lead-resistance errors).
    """
    vr = shunt_ratio(cfg, shunt_ohm)
    expected = vr * cfg.gain * cfg.excitation_V
    if measured_step_V == 0 or np.sign(measured_step_V) != np.sign(expected):
        raise AnalysisError(
            f"shunt step {measured_step_V:.4g} V has the wrong sign or is zero (expected about {expected:.4g} V); "
            "check which gauge is shunted and the amplifier polarity"
        )
    sim = float(volts_to_microstrain(np.array([expected]), cfg)[0])
    return ShuntCalibration(float(expected / measured_step_V), float(expected), float(measured_step_V), sim)


def dominant_frequency(x: np.ndarray, fs: float = FS, *, fmin_hz: float = 0.0, nfft: int | None = None) -> float:
    """Frequency (Hz) of the largest spectral peak above ``fmin_hz`` (Welch, Hann, 50 % overlap).

    >>> t = np.arange(8192) / FS
    >>> round(dominant_frequency(np.sin(2 * np.pi * 50.0 * t)))
    50
    """
    from scipy import signal

    x = np.asarray(x, dtype=float)
    if x.size < 8:
        return float("nan")
    nper = min(x.size, nfft or 4096)
    f, p = signal.welch(x, fs=fs, nperseg=nper, detrend="linear")
    sel = f > fmin_hz
    if not sel.any():
        return float("nan")
    return float(f[sel][np.argmax(p[sel])])


def strain_per_revolution(strain_microstrain: np.ndarray, crank: CrankAngle, *, n_harmonics: int = 3,
                          fmin_hz: float | None = None, nfft: int = 1024, block: int = 32,
                          vibration: bool = True) -> pd.DataFrame:
    """Per complete revolution: peak tension/compression, mean, and the vibration content of the strain.

    The kinematic (rigid-body) bending of the coupler repeats every revolution: it is the constant plus the
    first ``n_harmonics`` harmonics of the crank angle. They are least-squares fitted and removed per
    revolution; what is left is vibration (e.g. an excited coupler bending mode). Its RMS and the frequency of
    its largest spectral peak (Hann-windowed, zero-padded FFT of the revolution) are reported.

    Parameters
    ----------
    strain_microstrain : array
        Strain (microstrain) of the samples covered by ``crank``.
    crank : CrankAngle
    n_harmonics : int
        Crank harmonics treated as kinematic (removed before the spectrum). A mode close to one of these
        harmonics is partly absorbed by the fit (one revolution cannot separate them).
    fmin_hz : float, optional
        Lowest frequency considered for the dominant frequency; default half the crank frequency.
    nfft : int
        FFT length (zero padding) per revolution; the peak is refined by parabolic interpolation.
    block : int
        Revolutions processed at once (bounds memory).
    vibration : bool
        Compute the vibration columns (the costly part); ``False`` leaves them NaN.

    Returns
    -------
    DataFrame with ``revolution``, ``start_sample``, ``speed_rpm``, ``peak_tension_microstrain`` (max),
    ``peak_compression_microstrain`` (min), ``mean_microstrain``, ``range_microstrain``,
    ``vibration_rms_microstrain`` (RMS after removing the kinematic harmonics), ``dominant_frequency_Hz``
    (of that residual).
    """
    x = np.asarray(strain_microstrain, dtype=float)
    if n_harmonics < 0:
        raise UsageError("n_harmonics must be >= 0")
    red = per_revolution_reduce(x, crank)
    n_rev = red["n"].size
    fs = crank.fs
    cols = ["revolution", "start_sample", "speed_rpm", "peak_tension_microstrain", "peak_compression_microstrain",
            "mean_microstrain", "range_microstrain", "vibration_rms_microstrain", "dominant_frequency_Hz"]
    if n_rev == 0:
        return pd.DataFrame(columns=cols)
    lengths = red["n"]
    nfft = max(nfft, 1 << int(np.ceil(np.log2(int(lengths.max())))))
    freqs = np.fft.rfftfreq(nfft, 1.0 / fs)
    speed_rpm = 60.0 * fs / lengths
    f_lo = (0.5 * speed_rpm / 60.0) if fmin_hz is None else np.full(n_rev, float(fmin_hz))
    starts = red["start"] - crank.sample_offset
    vib_rms = np.full(n_rev, np.nan)
    dom = np.full(n_rev, np.nan)
    for b0 in range(0, n_rev if vibration else 0, block):  # loop over blocks of revolutions (memory bound), vectorised inside
        sl = slice(b0, min(b0 + block, n_rev))
        L = lengths[sl]
        lmax = int(L.max())
        j = np.arange(lmax)
        valid = j[None, :] < L[:, None]
        idx = np.where(valid, starts[sl, None] + j[None, :], 0)
        seg = np.where(valid, x[idx], 0.0)
        th = crank.angle_rad[idx]
        # design matrix [1, cos k th, sin k th] per sample, zero where padded; the harmonics by the angle-addition
        # recurrence (two trig evaluations per sample instead of 2 * n_harmonics); padding stays zero
        design = np.empty(th.shape + (1 + 2 * n_harmonics,))
        c1, s1 = np.cos(th), np.sin(th)
        design[..., 0] = valid
        if n_harmonics >= 1:
            design[..., 1] = c1 * valid
            design[..., 1 + n_harmonics] = s1 * valid
        for h in range(1, n_harmonics):  # loop over harmonics
            ck, sk = design[..., h], design[..., n_harmonics + h]
            design[..., h + 1] = ck * c1 - sk * s1
            design[..., n_harmonics + h + 1] = sk * c1 + ck * s1
        design_t = design.transpose(0, 2, 1)
        gram = design_t @ design
        rhs = design_t @ seg[..., None]
        coef = np.linalg.solve(gram, rhs)
        resid = np.where(valid, seg - (design @ coef)[..., 0], 0.0)
        vib_rms[sl] = np.sqrt((resid**2).sum(axis=1) / L)
        win = np.where(valid, 0.5 - 0.5 * np.cos(2 * np.pi * j[None, :] / np.maximum(L[:, None] - 1, 1)), 0.0)
        spec = np.abs(np.fft.rfft(resid * win, n=nfft, axis=1))
        spec = np.where(freqs[None, :] > f_lo[sl, None], spec, -np.inf)
        m = np.clip(np.argmax(spec, axis=1), 1, freqs.size - 2)
        # parabolic interpolation of the log magnitude around the maximum bin (refines a coarse nfft)
        rows = np.arange(m.size)
        with np.errstate(divide="ignore", invalid="ignore"):
            lo, mid, hi = (np.log(np.maximum(spec[rows, m + d], 1e-300)) for d in (-1, 0, 1))
            delta = 0.5 * (lo - hi) / (lo - 2 * mid + hi)
        delta = np.where(np.isfinite(delta) & (np.abs(delta) <= 0.5), delta, 0.0)
        dom[sl] = freqs[m] + delta * (freqs[1] - freqs[0])
    return pd.DataFrame({
        "revolution": red["revolution"],
        "start_sample": red["start"],
        "speed_rpm": speed_rpm,
        "peak_tension_microstrain": red["max"],
        "peak_compression_microstrain": red["min"],
        "mean_microstrain": red["mean"],
        "range_microstrain": red["max"] - red["min"],
        "vibration_rms_microstrain": vib_rms,
        "dominant_frequency_Hz": dom,
    })
