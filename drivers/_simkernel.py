"""Compiled inner loops of the simulated rig (numba; imported on first use by ``simulator``).

The simulator tabulates one revolution of every signal on a uniform grid of *time within the
revolution* once; a sample is then a linear interpolation in that table (at the table time of the drive's
speed fluctuation), plus the revolution's impact part (size spread, angle jitter), hum, drift, noise and the
ADC's quantisation and noise. Noise is counter-based: sample ``n`` of a seed always gets the same values
(a splitmix64 hash of the seed and ``n`` picks four entries of a table of standard-normal
quantiles), so any index range can be regenerated exactly and in any order.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# numba's on-disk cache does not notice changes to a compiled function of another file: after editing
# _cobskernel, delete drivers/__pycache__/_simkernel.* (a test in test_acquisition compares both encoders)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
NOISE_TABLE_BITS = 16


def normal_quantile_table() -> np.ndarray:
    """2**16 standard-normal quantiles at (i + ½) / 2**16, scaled to exactly unit variance (float64)."""
    from scipy.special import ndtri

    q = ndtri((np.arange(1 << NOISE_TABLE_BITS) + 0.5) / (1 << NOISE_TABLE_BITS))
    return q / np.sqrt(np.mean(q**2))


@njit(cache=True, nogil=True)
def splitmix64(x):
    """splitmix64 finaliser of a uint64 (a bijection with good avalanche)."""
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, nogil=True)
def table_time(t, warp):
    """Time within the tabulated motion (s) at device time ``t`` (s), and the speed factor d(table time)/dt.

    ``warp`` (k, 3): rows (amplitude s, angular frequency rad/s, phase rad) of the drive's speed fluctuation
    tau = t + sum A sin(w t + phi); no rows: tau = t."""
    tau = t
    rate = 1.0
    for r in range(warp.shape[0]):
        a = warp[r, 1] * t + warp[r, 2]
        tau += warp[r, 0] * math.sin(a)
        rate += warp[r, 0] * warp[r, 1] * math.cos(a)
    return tau, rate


@njit(cache=True, nogil=True)
def _position(tau, period, m):
    """(revolution, row, fraction) of table time ``tau`` in a table of ``m`` intervals over one revolution."""
    rev = math.floor(tau * (1.0 / period))
    u = (tau - rev * period) * (m * (1.0 / period))
    k = int(u)
    if k >= m:
        k = m - 1
    elif k < 0:
        k = 0
    return rev, k, u - k


@njit(cache=True, nogil=True)
def revolution_draws(rev, rev_key, noise_table):
    """Per-revolution random numbers of the realism effects: (size z, angle z, uniform u1, uniform u2).

    A pure function of the key and the revolution number (splitmix64 hash, like the sample noise)."""
    mask = np.uint64((1 << 16) - 1)
    h = splitmix64(np.uint64(rev & 0x7FFFFFFFFFFFFFFF) ^ rev_key)
    z1 = noise_table[np.int64(h & mask)]
    z2 = noise_table[np.int64((h >> np.uint64(16)) & mask)]
    u1 = (np.float64((h >> np.uint64(32)) & mask) + 0.5) / 65536.0
    u2 = (np.float64((h >> np.uint64(48)) & mask) + 0.5) / 65536.0
    return z1, z2, u1, u2


@njit(cache=True, nogil=True)
def impact_part(tau, period, m, resid, cut, spread, jitter_s, rev_key, noise_table):
    """The impact part of the acceleration (m/s²) at table time ``tau``: the residual row ``resid`` (clearance
    minus ideal-joint signal over one revolution) scaled by the revolution's size factor exp(spread z1) and
    shifted in time by jitter_s z2. Revolutions of the effects start at table time ``cut`` (where the residual
    is quietest)."""
    if spread == 0.0 and jitter_s == 0.0:
        _, k, f = _position(tau, period, m)
        return resid[k] + f * (resid[k + 1] - resid[k])
    r = math.floor((tau - cut) * (1.0 / period))
    z1, z2, _, _ = revolution_draws(np.int64(r), rev_key, noise_table)
    _, k, f = _position(tau - jitter_s * z2, period, m)
    return math.exp(spread * z1) * (resid[k] + f * (resid[k + 1] - resid[k]))


@njit(cache=True, nogil=True)
def lookup(first, n, dt, period, table, accel_row, resid, cut, spread, jitter_s, rev_key, noise_table, warp,
                tach_row, out):
    """:func:`lookup` with the drive's speed fluctuation (``warp``) and the impact spread: row ``accel_row`` gets
    :func:`impact_part` added, row ``tach_row`` is scaled by the speed factor."""
    m = table.shape[1] - 1
    two_pi = 2.0 * math.pi
    for i in range(n):
        tau, rate = table_time((first + i) * dt, warp)
        rev, k, f = _position(tau, period, m)
        for c in range(table.shape[0]):
            row = table[c]
            out[i, c] = row[k] + f * (row[k + 1] - row[k])
        out[i, 0] += two_pi * rev
        out[i, accel_row] += impact_part(tau, period, m, resid, cut, spread, jitter_s, rev_key, noise_table)
        out[i, tach_row] *= rate


@njit(cache=True, nogil=True)
def counts(first, n, dt, period, angle, analog, gain, offset, max_count, noise_rms, noise_table, key,
                pulse_angle, index_value, resid, cut, spread, jitter_s, rev_key, warp, tach_col, tones, adc_lsb,
                pulse_fault, out):
    """:func:`counts` of the realistic rig (docs/drivers.md, "Realism").

    Column 0 (accelerometer) gets :func:`impact_part` and the ``tones`` ((k, 3): amplitude m/s², angular
    frequency rad/s, phase: mains hum, its harmonics and the slow drift) added; column ``tach_col`` is scaled
    by the speed factor of ``warp``; every analog column gets ``adc_lsb`` counts rms of ADC noise; the index
    pulse of a revolution is missed with probability ``pulse_fault`` and doubled (a second pulse at a random
    angle in 15-85 % of the revolution) with the same probability. All of it is a pure function of the seed and the index."""
    m = angle.shape[0] - 1
    n_analog = analog.shape[0]
    mask = np.uint64((1 << 16) - 1)
    for i in range(n):
        sample = first + i
        t = sample * dt
        tau, rate = table_time(t, warp)
        rev, k, f = _position(tau, period, m)
        h = splitmix64(np.uint64(sample) ^ key)
        g = splitmix64(h ^ rev_key)
        for j in range(n_analog):
            if j > 0 and j % 4 == 0:  # four 16-bit draws per hash
                h = splitmix64(h)
                g = splitmix64(g)
            row = analog[j]
            v = row[k] + f * (row[k + 1] - row[k])
            if j == 0:
                v += impact_part(tau, period, m, resid, cut, spread, jitter_s, rev_key, noise_table)
                for r in range(tones.shape[0]):
                    v += tones[r, 0] * math.sin(tones[r, 1] * t + tones[r, 2])
            elif j == tach_col:
                v *= rate
            v += noise_rms[j] * noise_table[np.int64((h >> np.uint64(16 * (j % 4))) & mask)]
            x = v * gain[j] + offset[j] + 0.5
            if adc_lsb > 0.0:
                x += adc_lsb * noise_table[np.int64((g >> np.uint64(16 * (j % 4))) & mask)]
            if x < 0.0:
                x = 0.0
            elif x > max_count[j]:
                x = max_count[j]
            out[i, j] = np.uint16(int(x))  # x >= 0: truncation is floor
        a = angle[k] + f * (angle[k + 1] - angle[k])
        pulse = a < pulse_angle
        if pulse_fault > 0.0:
            _, _, u1, u2 = revolution_draws(np.int64(rev), rev_key, noise_table)
            if pulse and u1 < pulse_fault:
                pulse = False  # missed
            elif u2 < pulse_fault:  # doubled: a spurious pulse somewhere in 15-85 % of the revolution
                at = 2.0 * math.pi * (0.15 + 0.7 * (u2 / pulse_fault))
                if at <= a < at + pulse_angle:
                    pulse = True
        out[i, n_analog] = index_value if pulse else 0


@njit(cache=True, nogil=True)
def revolution_draws_many(revs, rev_key, noise_table, out):
    """:func:`revolution_draws` of every revolution in ``revs`` into ``out`` ((n, 4) float64)."""
    for i in range(revs.shape[0]):
        z1, z2, u1, u2 = revolution_draws(revs[i], rev_key, noise_table)
        out[i, 0] = z1
        out[i, 1] = z2
        out[i, 2] = u1
        out[i, 3] = u2
