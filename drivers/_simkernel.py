"""Compiled inner loops of the simulated rig (numba; imported on first use by ``simulator``).

The simulator tabulates one revolution of every signal on a uniform grid of *time within the
revolution* once; a sample is then a linear interpolation in that table, plus noise, plus the
ADC's quantisation. Noise is counter-based: sample ``n`` of a seed always gets the same values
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
def _table_position(sample, dt, period, m):
    """(revolution, row, fraction) of a sample in a table of ``m`` intervals over one revolution."""
    t = sample * dt
    rev = math.floor(t * (1.0 / period))
    u = (t - rev * period) * (m * (1.0 / period))
    k = int(u)
    if k >= m:
        k = m - 1
    elif k < 0:
        k = 0
    return rev, k, u - k


@njit(cache=True, nogil=True)
def lookup(first, n, dt, period, table, out):
    """``out[i, c]`` = row ``c`` of ``table`` ((n_cols, m + 1), one revolution) at sample ``first + i``.

    Row 0 must be the crank angle within the revolution (rad); it is returned unwrapped.
    """
    m = table.shape[1] - 1
    two_pi = 2.0 * math.pi
    for i in range(n):
        rev, k, f = _table_position(first + i, dt, period, m)
        for c in range(table.shape[0]):
            row = table[c]
            out[i, c] = row[k] + f * (row[k + 1] - row[k])
        out[i, 0] += two_pi * rev


@njit(cache=True, nogil=True)
def counts(first, n, dt, period, angle, analog, gain, offset, max_count, noise_rms, noise_table, key,
           pulse_angle, index_value, out):
    """Raw ADC counts of samples ``first .. first+n-1`` into ``out`` ((n, n_analog + 1) uint16).

    Analog channel ``j`` is row ``analog[j]`` ((n_analog, m + 1), one revolution) plus
    ``noise_rms[j]`` times a unit normal, quantised as ``floor(value * gain[j] + offset[j] + ½)``
    and clipped to ``0..max_count[j]``; the last column is ``index_value`` while the crank angle
    (``angle``, (m + 1,)) is below ``pulse_angle``.
    """
    m = angle.shape[0] - 1
    n_analog = analog.shape[0]
    mask = np.uint64((1 << 16) - 1)
    for i in range(n):
        sample = first + i
        _, k, f = _table_position(sample, dt, period, m)
        h = splitmix64(np.uint64(sample) ^ key)
        for j in range(n_analog):
            if j > 0 and j % 4 == 0:  # four 16-bit draws per hash
                h = splitmix64(h)
            row = analog[j]
            v = row[k] + f * (row[k + 1] - row[k])
            v += noise_rms[j] * noise_table[np.int64((h >> np.uint64(16 * (j % 4))) & mask)]
            x = v * gain[j] + offset[j] + 0.5
            if x < 0.0:
                x = 0.0
            elif x > max_count[j]:
                x = max_count[j]
            out[i, j] = np.uint16(int(x))  # x >= 0: truncation is floor
        out[i, n_analog] = index_value if angle[k] + f * (angle[k + 1] - angle[k]) < pulse_angle else 0


