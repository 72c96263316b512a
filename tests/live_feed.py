"""Test helpers for the live view: simulated rig counts with an injected impact, fed to a LiveSource."""
from __future__ import annotations

import threading
import time

import numpy as np

from labrig.rig import SAMPLE_PERIOD_S, Conditions
from labrig.drivers.sensors import DigitalChannel, sensors_from_identification
from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.session import ChannelSpec

FS = 1.0 / SAMPLE_PERIOD_S


def simulated_rig(speed_rpm: float = 277.0, clearance_mm: float = 1.0, seed: int = 1) -> tuple[RigSignals, list[ChannelSpec]]:
    """The simulator's signals and the channel specs an acquisition would record them with."""
    conditions = Conditions(speed_rpm=speed_rpm, clearance_mm=clearance_mm, coupler="steel-5mm")
    signals = RigSignals(SimConfig(conditions=conditions, seed=seed))
    signals.prepare()
    channels = signals.identification()["channels"]
    sensors = sensors_from_identification(channels)
    specs = []
    for ch in channels:
        desc = sensors[ch["name"]].describe() if ch["name"] in sensors else DigitalChannel().describe()
        specs.append(ChannelSpec(**desc, raw_dtype="uint16"))
    return signals, specs


def ringing_burst(amplitude_m_s2: float, n: int = 60, freq_hz: float = 2200.0, decay_s: float = 0.004) -> np.ndarray:
    """A clearance impact as the accelerometer sees it: a decaying ring starting at its peak (m/s^2)."""
    t = np.arange(n) / FS
    return amplitude_m_s2 * np.cos(2 * np.pi * freq_hz * t) * np.exp(-t / decay_s)


def counts_with_impact(signals: RigSignals, specs: list[ChannelSpec], first: int, n: int,
                       impact_sample: int | None, amplitude_m_s2: float) -> np.ndarray:
    """Raw counts of samples ``first .. first+n-1`` with an injected burst added to the acceleration."""
    raw = signals.counts(first, n)
    if impact_sample is not None:
        burst = ringing_burst(amplitude_m_s2)
        lo, hi = max(first, impact_sample), min(first + n, impact_sample + len(burst))
        if hi > lo:
            spec = specs[0]
            phys = raw[lo - first:hi - first, 0] * spec.scale + spec.offset + burst[lo - impact_sample:hi - impact_sample]
            raw[lo - first:hi - first, 0] = np.clip(np.round((phys - spec.offset) / spec.scale), 0, 65535)
    return raw


class RealTimeFeeder(threading.Thread):
    """Feeds a LiveSource at the rig's sample rate, in blocks of ``block`` samples, like a recorder."""

    def __init__(self, source, signals, specs, *, impact_sample: int | None = None, amplitude_m_s2: float = 0.0,
                 block: int = 256, gap: tuple[int, int] | None = None) -> None:
        super().__init__(daemon=True)
        self.source, self.signals, self.specs = source, signals, specs
        self.impact_sample, self.amplitude = impact_sample, amplitude_m_s2
        self.block_samples = block
        self.gap = gap  # (first, stop) sample indices marked lost
        self.stop_event = threading.Event()
        self.sent = 0

    def run(self) -> None:
        t0 = time.monotonic()
        while not self.stop_event.is_set():
            due = int((time.monotonic() - t0) * FS)
            while self.sent + self.block_samples <= due:
                raw = counts_with_impact(self.signals, self.specs, self.sent, self.block_samples,
                                         self.impact_sample, self.amplitude)
                valid = np.ones(len(raw), dtype=bool)
                if self.gap is not None:
                    idx = self.sent + np.arange(len(raw))
                    valid &= (idx < self.gap[0]) | (idx >= self.gap[1])
                self.source.block(self.sent, raw, valid)
                self.sent += self.block_samples
            self.stop_event.wait(0.02)

    def stop(self) -> None:
        self.stop_event.set()
        self.join(timeout=5)
