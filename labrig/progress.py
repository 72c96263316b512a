"""Progress on stderr that tells the truth: a stage line before slow preparation, then one live line.

* :func:`prepare_message`: "preparing the simulated rig (first run compiles, ~20 s)..." — printed before
  the simulated devices are built, so a first run (empty numba cache) is not silent;
* :class:`ProgressLine`: the acquisition line (``labrig acquire``, ``labrig replay --to``, ``labrig demo``):
  elapsed / target seconds, ETA, crank speed ("—" until the tachometer has a value, never ``nan``), and the
  rate counted from the first sample (the time before it is preparation, not the DAQ's rate);
* :class:`ItemProgress`: "analysing 2/5: run42.h5, ETA 6 s" for commands over many sessions (``report``,
  ``analyze compare``).

All of them are off with ``--quiet`` (:mod:`labrig.log`), with ``--no-progress``, and when stderr is not
a terminal (unless forced on).
"""
from __future__ import annotations

import importlib.util
import math
import sys
import time
from pathlib import Path
from typing import Callable, TextIO

from labrig.acquisition_result import ArrivalRate
from labrig.rig import SAMPLE_PERIOD_S

#: how long the first run's compilation of the simulated rig takes (s): measured 26-33 s with an empty numba
#: cache on the 2-core CI machine under load (`labrig demo --fast` in a fresh clone)
FIRST_RUN_COMPILE_S = 30

#: the packages whose compiled (numba) kernels the simulated rig needs
_COMPILED_PACKAGES = ("labrig.drivers", "labrig.analysis.model")


def numba_cache_cold() -> bool:
    """True when the compiled kernels of the simulated rig are not cached yet (no ``*.nbi`` index files)."""
    for name in _COMPILED_PACKAGES:
        spec = importlib.util.find_spec(name)
        for folder in (spec.submodule_search_locations or []) if spec else []:
            if not any((Path(folder) / "__pycache__").glob("*.nbi")):
                return True
    return False


def prepare_message(cold: bool | None = None) -> str:
    """The stage line printed before the simulated rig is built.

    >>> prepare_message(cold=True)
    'preparing the simulated rig (first run compiles, ~30 s)...'
    >>> prepare_message(cold=False)
    'preparing the simulated rig...'
    """
    cold = numba_cache_cold() if cold is None else cold
    return "preparing the simulated rig" + (f" (first run compiles, ~{FIRST_RUN_COMPILE_S} s)" if cold else "") + "..."


def _enabled(enabled: bool | None, stream: TextIO) -> bool:
    from labrig import log

    on = stream.isatty() if enabled is None else enabled
    return bool(on) and log.verbosity >= 0  # --quiet silences progress too


def _seconds(s: float) -> str:
    """A duration for people.

    >>> _seconds(5.2), _seconds(75), _seconds(float("nan"))
    ('5 s', '1 min 15 s', '—')
    """
    if not math.isfinite(s) or s < 0:
        return "—"
    s = int(round(s))
    return f"{s} s" if s < 60 else f"{s // 60} min {s % 60} s"


def format_progress(n_samples: int, target_samples: int | None, crank_rpm: float, rate_hz: float | None,
                    gaps: int, lost_samples: int) -> str:
    """The acquisition progress line (no NaN: unknown values are "—").

    >>> format_progress(0, 4098, float("nan"), None, 0, 0)
    '[....................]   0.00/1.00 s  ETA —  crank — rpm  — samples/s  gaps 0  lost 0'
    >>> format_progress(2049, 4098, 277.04, 4098.0, 0, 0)
    '[##########..........]   0.50/1.00 s  ETA 0 s  crank 277.0 rpm  4098 samples/s  gaps 0  lost 0'
    """
    frac = min(n_samples / target_samples, 1.0) if target_samples else 0.0
    bar = "#" * int(20 * frac) + "." * (20 - int(20 * frac))
    total = f"/{target_samples * SAMPLE_PERIOD_S:.2f}" if target_samples else ""
    rate_ok = rate_hz is not None and math.isfinite(rate_hz) and rate_hz > 0
    eta = (_seconds((target_samples - n_samples) / rate_hz) if target_samples and rate_ok else "—")
    crank = f"{crank_rpm:.1f}" if math.isfinite(crank_rpm) else "—"
    rate = f"{rate_hz:.0f}" if rate_ok else "—"
    return (f"[{bar}] {n_samples * SAMPLE_PERIOD_S:6.2f}{total} s  ETA {eta}  crank {crank} rpm  {rate} samples/s  "
            f"gaps {gaps}  lost {lost_samples}")


class ProgressLine:
    """The live acquisition line on stderr; a callable for :func:`labrig.acquisition.acquire`'s ``progress``.

    The rate is the acquisition's own estimator (:class:`labrig.acquisition_result.ArrivalRate`) fed with
    the snapshots: counted from the first snapshot with data (the preparation before the first sample does
    not count as a slow DAQ), over the second half of the time since (a late start's backlog does not count
    as a fast one); "—" until it spans a quarter of a second.
    """

    def __init__(self, enabled: bool | None = None, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = stream or sys.stderr
        self.enabled = _enabled(enabled, self.stream)
        self.clock = clock
        self._arrivals = ArrivalRate()
        self._shown = False

    def stage(self, message: str) -> None:
        """A line of its own for a slow step before the progress starts."""
        if self.enabled:
            self.stream.write(message + "\n")
            self.stream.flush()

    def rate(self, n_samples: int) -> float | None:
        """Samples per second from the first sample on (None until the snapshots with samples span 0.25 s)."""
        if n_samples > 0:
            self._arrivals.add(self.clock(), n_samples)
        rate = self._arrivals.rate_hz()
        return rate if math.isfinite(rate) else None

    def __call__(self, p) -> None:
        rate = self.rate(p.n_samples)
        if not self.enabled:
            return
        self.stream.write("\r" + format_progress(p.n_samples, p.target_samples, p.crank_rpm, rate, p.gaps,
                                                 p.lost_samples) + "   ")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        if self.enabled and self._shown:
            self.stream.write("\n")
            self.stream.flush()


class ItemProgress:
    """"analysing 2/5: name, ETA 6 s" on stderr while a command works through several sessions (call it with
    each item's name as it begins)."""

    def __init__(self, verb: str, total: int, enabled: bool | None = None, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = stream or sys.stderr
        self.enabled = _enabled(enabled, self.stream) and total > 0
        self.verb, self.total, self.clock = verb, total, clock
        self.t0 = clock()
        self.done = 0

    def line(self, name: str) -> str:
        """The line shown while item ``done + 1`` (``name``) is being worked on.

        >>> ItemProgress("analysing", 3, enabled=False, clock=lambda: 0.0).line("a.h5")
        'analysing 1/3: a.h5, ETA —'
        """
        elapsed = self.clock() - self.t0
        eta = _seconds(elapsed / self.done * (self.total - self.done)) if self.done else "—"
        return f"{self.verb} {self.done + 1}/{self.total}: {name}, ETA {eta}"

    def __call__(self, name: str) -> None:
        """Item ``name`` begins (the ones before it are done)."""
        if self.enabled:
            self.stream.write("\r" + self.line(name) + "\x1b[K")
            self.stream.flush()
        self.done += 1

    def close(self) -> None:
        if self.enabled:
            self.stream.write(f"\r{self.verb} {self.total} session(s) done in {_seconds(self.clock() - self.t0)}\x1b[K\n")
            self.stream.flush()


__all__ = ["FIRST_RUN_COMPILE_S", "ItemProgress", "ProgressLine", "format_progress", "numba_cache_cold",
           "prepare_message"]
