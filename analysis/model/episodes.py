"""Impacts as contact episodes (docs/model.md §D11): a bounce train of the journal is one impact.

Split from :mod:`labrig.analysis.model.response` (which re-exports every name here, holds the episode gap,
:func:`~labrig.analysis.model.response.episode_gap_s`, and applies them with ``impacts="episodes"``, the
identified rig's rule).
"""
from __future__ import annotations

import math

import numpy as np



def contact_episodes(onset_t_s: np.ndarray, gap_s: float) -> list[tuple[int, int]]:
    """Group contacts (onset times in time order, s) into episodes: a contact whose onset follows the onset of
    the one before by less than ``gap_s`` belongs to that one's episode. Returns (first, last) indices per
    episode. The spacing is counted between onsets, not from the end of a contact: what the chain rings with is
    the impulse at a contact's onset; a contact that slides on ends smoothly (the journal leaves the wall
    slowly), and a journal that leaves after a long slide and strikes again a moment later makes a new impact.

    >>> contact_episodes(np.array([0.0, 2e-3, 4e-3, 20e-3]), 3.2e-3)
    [(0, 2), (3, 3)]
    """
    on = np.asarray(onset_t_s, dtype=float)
    out: list[tuple[int, int]] = []
    for i in range(on.size):
        if out and on[i] - on[i - 1] < gap_s:
            out[-1] = (out[-1][0], i)
        else:
            out.append((i, i))
    return out


def episode_impacts(excess: np.ndarray, threshold: float, onset_t_s: np.ndarray, end_t_s: np.ndarray,
                    peak_force_N: np.ndarray, omega_rad_s: float, gap_s: float):
    """Impacts of one steady revolution as contact episodes (:func:`contact_episodes`).

    ``excess`` is the recorded acceleration minus the ideal-joint curve through the chain (m/s², on the crank
    grid theta = 2 pi i / n of the periodic revolution); ``onset_t_s``, ``end_t_s`` and ``peak_force_N`` every
    contact of the simulation, times relative to the start of that revolution (s; earlier revolutions negative).
    An episode is an impact of the revolution when its first contact lies in it and its size — the largest
    |excess| from its first contact to ``gap_s`` after its last one's end (or the next episode's onset, if
    sooner) — reaches ``threshold``.
    Returns (angle of the first contact, rad in [0, 2 pi); largest peak normal force, N; size, m/s²; span, rad),
    one entry per impact, by angle.
    """
    n = excess.size
    dth = 2 * math.pi / n
    x = np.abs(np.asarray(excess, dtype=float))
    period = 2 * math.pi / omega_rad_s
    on, end, pk = (np.asarray(v, dtype=float) for v in (onset_t_s, end_t_s, peak_force_N))
    rows = []
    for a, b in contact_episodes(on, gap_s):
        if not 0.0 <= on[a] < period:
            continue
        stop = end[b] if np.isfinite(end[b]) else on[b]
        if b + 1 < on.size:
            stop = min(stop, on[b + 1])   # the burst ends where the next episode's first contact begins
        a0, a1 = on[a] * omega_rad_s, (stop + gap_s) * omega_rad_s
        idx = np.arange(int(math.floor(a0 / dth)), int(math.ceil(a1 / dth)) + 1) % n
        size = float(x[idx].max())
        if size >= threshold:
            rows.append((a0, float(pk[a:b + 1].max()), size, a1 - a0))
    rows.sort()
    cols = [np.asarray(c, dtype=float) for c in zip(*rows)] if rows else [np.zeros(0)] * 4
    return tuple(cols)
