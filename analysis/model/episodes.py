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
    |excess| over its window (:func:`episode_windows`: from its first contact to ``gap_s`` after its last one's
    end, or after that one's onset when it slides on) — reaches ``threshold``.
    Returns (angle of the first contact, rad in [0, 2 pi); largest peak normal force, N; size, m/s²; span, rad),
    one entry per impact, by angle.
    """
    return _columns([r for r in _episode_rows(excess, onset_t_s, end_t_s, peak_force_N, omega_rad_s, gap_s)
                     if r[2] >= threshold], 4)


def _episode_rows(excess, onset_t_s, end_t_s, peak_force_N, omega_rad_s, gap_s) -> list[tuple[float, ...]]:
    """(angle, largest peak force, size, span) of every episode whose first contact lies in the revolution, by
    angle (:func:`episode_impacts`, which keeps those that reach the visibility threshold)."""
    n = excess.size
    dth = 2 * math.pi / n
    x = np.abs(np.asarray(excess, dtype=float))
    period = 2 * math.pi / omega_rad_s
    on, end, pk = (np.asarray(v, dtype=float) for v in (onset_t_s, end_t_s, peak_force_N))
    rows = []
    for (a, b), (t0, t1) in zip(contact_episodes(on, gap_s), episode_windows(on, end, gap_s, 0.0)):
        if not 0.0 <= on[a] < period:
            continue
        a0, a1 = t0 * omega_rad_s, t1 * omega_rad_s
        idx = np.arange(int(math.floor(a0 / dth)), int(math.ceil(a1 / dth)) + 1) % n
        rows.append((a0, float(pk[a:b + 1].max()), float(x[idx].max()), a1 - a0))
    rows.sort()
    return rows


def _columns(rows: list[tuple], n_cols: int) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(c, dtype=float) for c in zip(*rows)) if rows else (np.zeros(0),) * n_cols


def subvisible_events(excess: np.ndarray, threshold: float, floor: float, onset_t_s: np.ndarray,
                      end_t_s: np.ndarray, omega_rad_s: float, gap_s: float, lead_s: float,
                      visible_transients: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))):
    """Events of one steady revolution below the visibility rule that a record can still show (docs/model.md
    §D13): contact episodes whose size (:func:`episode_impacts`) lies in [``floor``, ``threshold``), and
    stretches outside every episode's window and every visible transient (``visible_transients``: angles, spans,
    rad; :func:`transients`) where the excess stands out of the ideal-joint curve by ``floor`` (m/s²) but, there,
    never by ``threshold``. Arguments as :func:`episode_impacts` and :func:`episode_windows` (``lead_s``).

    Returns (angle, rad in [0, 2 pi); span, rad; size, m/s²; kind: ``"episode"`` or ``"transient"``), by angle.

    >>> x = np.zeros(360); x[10] = 8.0; x[100] = 5.0; x[200] = 3.0; x[300] = 12.0
    >>> on, end = np.array([10 / 360, 100 / 360]), np.array([10.5 / 360, 100.5 / 360])   # two contacts, 1 s/rev
    >>> ang, span, size, kind = subvisible_events(x, 10.0, 4.0, on, end, 2 * np.pi, 0.01, 0.0)
    >>> np.round(np.degrees(ang)).tolist(), size.tolist(), kind.tolist()   # 200 is below the floor, 300 visible
    ([10.0, 100.0], [8.0, 5.0], ['episode', 'episode'])
    """
    on, end = np.asarray(onset_t_s, dtype=float), np.asarray(end_t_s, dtype=float)
    rows = [(a, span, size, "episode") for a, _, size, span in
            _episode_rows(excess, on, end, np.zeros(on.size), omega_rad_s, gap_s) if floor <= size < threshold]
    explained = episode_windows(on, end, gap_s, lead_s) + [
        (a / omega_rad_s, (a + s) / omega_rad_s) for a, s in zip(*visible_transients)]
    rows += [(a, span, size, "transient") for a, size, span in
             zip(*transients(excess, floor, explained, omega_rad_s, gap_s)) if size < threshold]
    rows.sort()
    if not rows:
        return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype="<U9")
    ang, span, size, kind = zip(*rows)
    return np.asarray(ang, dtype=float), np.asarray(span, dtype=float), np.asarray(size, dtype=float), \
        np.asarray(kind, dtype="<U9")


def episode_windows(onset_t_s: np.ndarray, end_t_s: np.ndarray, gap_s: float, lead_s: float
                    ) -> list[tuple[float, float]]:
    """Time windows (s) the contact episodes explain in the record: from ``lead_s`` before an episode's first
    onset to ``gap_s`` after its last contact's end (or the next episode's onset, if sooner) — the chain's
    response to its contacts. A last contact that lasts longer than ``gap_s`` is a slide (the journal pressed
    against the wall, often until the next train): the chain rang with its onset, so the window ends ``gap_s``
    after that onset; what the slide itself records is the force's doing (:func:`transients`). Every episode,
    seen or not; times as given (relative to a revolution's start).

    >>> w = episode_windows(np.array([0.0, 1e-3, 20e-3]), np.array([0.5e-3, 1.5e-3, 90e-3]), 3e-3, 0.0)
    >>> [(round(t0, 6), round(t1, 6)) for t0, t1 in w]     # the last contact slides for 70 ms
    [(0.0, 0.0045), (0.02, 0.023)]
    """
    on, end = np.asarray(onset_t_s, dtype=float), np.asarray(end_t_s, dtype=float)
    out = []
    for a, b in contact_episodes(on, gap_s):
        stop = end[b] if np.isfinite(end[b]) and end[b] - on[b] <= gap_s else on[b]
        if b + 1 < on.size:
            stop = min(stop, on[b + 1])   # the burst ends where the next episode's first contact begins
        out.append((float(on[a] - lead_s), float(stop + gap_s)))
    return out


def transients(excess: np.ndarray, threshold: float, windows: list[tuple[float, float]], omega_rad_s: float,
               gap_s: float):
    """Visible transients without a contact (docs/model.md §D12): where the recorded acceleration stands out of
    the ideal-joint curve by ``threshold`` (m/s²) outside every window a contact episode explains (``windows``,
    s from the start of the revolution: :func:`episode_windows`). The journal does this when it slides round the
    sleeve while pressed against it and the joint force swings round within a millisecond: the follower's
    acceleration follows the force, so a real accelerometer records it too, but it is not an impact (no
    approach velocity is destroyed). ``excess`` is on the crank grid of the periodic revolution; the windows
    that overlap it count (the revolution before's reaching into it too).

    Samples above the threshold closer than ``gap_s`` (crank rotation ``gap_s`` x ``omega_rad_s``) are one
    transient. Returns (angle of its first sample above the threshold, rad in [0, 2 pi); size, m/s²; span, rad
    to ``gap_s`` after its last one), by angle.

    >>> x = np.zeros(360); x[100:104] = 5.0; x[300] = 5.0; x[306] = 4.0; x[303] = 9.0
    >>> ang, size, span = transients(x, 2.0, [(302 / 360, 304 / 360)], 2 * np.pi, 0.02)
    >>> np.round(np.degrees(ang), 1).tolist(), size.tolist()   # 300 and 306 are split by the episode at 303
    ([100.0, 300.0, 306.0], [5.0, 5.0, 4.0])
    """
    x = np.abs(np.asarray(excess, dtype=float))
    n = x.size
    dth = 2 * math.pi / n
    explained = np.zeros(n, bool)
    period = 2 * math.pi / omega_rad_s
    for t0, t1 in windows:
        if t1 < 0.0 or t0 >= period:
            continue   # another revolution's (the settling ones are not the steady revolution's)
        i0, i1 = int(math.floor(t0 * omega_rad_s / dth)), int(math.ceil(t1 * omega_rad_s / dth))
        if i1 - i0 >= n:
            explained[:] = True
        elif i1 >= i0:
            explained[np.arange(i0, i1 + 1) % n] = True
    hot = np.flatnonzero((x >= threshold) & ~explained)
    if hot.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    join = max(int(math.ceil(gap_s * omega_rad_s / dth)), 1)
    # a run of hot samples ends at a gap longer than the join or at an explained sample (an episode between)
    seen = np.concatenate(([0], np.cumsum(explained)))                  # explained samples before index i
    nxt = np.append(hot[1:], hot[0] + n)
    between = np.where(nxt < n, seen[np.minimum(nxt, n)] - seen[hot + 1],
                       seen[n] - seen[hot + 1] + seen[np.mod(nxt, n)])
    cut = np.flatnonzero((nxt - hot > join) | (between > 0))              # the ends of the runs, round the circle
    if cut.size == 0:
        cut = np.array([hot.size - 1])
    starts, ends = hot[(np.roll(cut, 1) + 1) % hot.size], hot[cut]
    rows = []
    for s, e in zip(starts, ends):
        idx = np.arange(s, e + (n if e < s else 0) + 1) % n
        size = float(x[idx][~explained[idx]].max())
        rows.append((s * dth, size, (idx.size - 1) * dth + gap_s * omega_rad_s))
    rows.sort()
    return _columns(rows, 3)
