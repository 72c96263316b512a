"""The simulated rig's ground truth (split from :mod:`labrig.drivers.simulator`, whose :class:`RigSignals` has
these methods): where the device plays the model's impacts, its visible transients without a contact and the
events below the visibility rule that a record still shows (docs/model.md §D11-§D13), and the compiled loops."""
from __future__ import annotations

import functools
from typing import Any

import numpy as np

from labrig.analysis.model.response import SUBVISIBLE_EXCESS_FRACTION
from labrig.rig import SAMPLE_PERIOD_S

#: a sub-visible event is in the truth only when its size reaches this many times the session's accelerometer
#: noise rms (docs/model.md §D13): the impact detector's own threshold (``ImpactParams.threshold_sigma``), below
#: which no record can show it — a burst's RMS envelope does not exceed its peak |a|
SUBVISIBLE_NOISE_MULTIPLE = 4.0


class SimTruth:
    """The truth methods of :class:`~labrig.drivers.simulator.RigSignals` (which gives ``cycle``,
    ``config``, ``_angle_table``, ``_cycle_tables``, ``_realism``, ``table_time_of``, ``time_of_table_time``,
    ``_table_time_of_angle``, ``sample_truth`` and ``accel_noise_rms``)."""

    def truth(self, n_samples: int, per_sample_limit: int | None = None,
              sample_truth: dict[str, np.ndarray] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Ground truth of samples 0..n_samples-1: impacts, visible transients without a contact (``transient_*``:
        recorded, but not impacts; docs/model.md §D12), crank angle, speed, strain.

        Impact truth covers all samples; the per-sample arrays the first ``per_sample_limit`` samples.
        ``sample_truth``: the per-sample arrays from :meth:`sample_truth`, computed beforehand for at
        least that many samples (e.g. while recording); they are cut to length.
        """
        order, t, rev_at, angles, factor, keep = self._played_events(self.cycle.impact_angles_rad, n_samples)
        n_rev = rev_at.size // max(order.size, 1)
        peaks = np.tile(np.asarray(self.cycle.impact_peak_force_N, dtype=np.float64)[order], n_rev)
        sizes = np.tile(self.impact_sizes_m_s2()[order], n_rev) * factor
        phases = np.mod(np.asarray(self.cycle.impact_angles_rad, dtype=np.float64), 2 * np.pi)[order]
        n_per_sample = n_samples if per_sample_limit is None else min(n_samples, per_sample_limit)
        arrays = {
            "impact_t_s": t[keep],
            "impact_sample": np.rint(t[keep] / SAMPLE_PERIOD_S).astype(np.int64),
            "impact_revolution": rev_at[keep].astype(np.int64),
            "impact_crank_angle_deg": np.degrees(np.mod(angles[keep], 2 * np.pi)),
            "impact_peak_contact_force_N": peaks[keep],
            "impact_size_m_s2": sizes[keep],
        }
        c = self.cycle
        # visible transients without a contact (the journal sliding while pressed: recorded, not impacts), and
        # the events below the visibility rule that the record still shows (docs/model.md §D13): neither required
        # nor false
        arrays.update(self._played_spans("transient", c.transient_angles_rad, c.transient_span_rad,
                                         c.transient_excess_m_s2, n_samples))
        sub = self._played_spans("subvisible", c.subvisible_angles_rad, c.subvisible_span_rad,
                                 c.subvisible_excess_m_s2, n_samples, c.subvisible_kind)
        loud = sub["subvisible_size_m_s2"] >= SUBVISIBLE_NOISE_MULTIPLE * self.accel_noise_rms()
        arrays.update({k: v[loud] for k, v in sub.items()})
        if sample_truth is None or min(len(v) for v in sample_truth.values()) < n_per_sample:
            sample_truth = self.sample_truth(n_per_sample)
        arrays.update({name: v[:n_per_sample] for name, v in sample_truth.items()})
        attrs = {
            "source": "labrig simulated device",
            "sim_url": self.config.to_url(),
            "revolution_period_s": self.revolution_period_s,
            "impact_angles_per_revolution_deg": np.degrees(phases).tolist(),
            "units": {"impact_t_s": "s", "crank_angle_deg": "deg", "crank_speed_rpm": "rpm", "accel_m_s2": "m/s^2",
                      "strain_microstrain": "microstrain", "input_torque_Nm": "N*m",
                      "impact_peak_contact_force_N": "N", "impact_crank_angle_deg": "deg", "impact_size_m_s2": "m/s^2",
                      "transient_t_s": "s", "transient_crank_angle_deg": "deg", "transient_span_s": "s",
                      "transient_size_m_s2": "m/s^2", "subvisible_t_s": "s", "subvisible_crank_angle_deg": "deg",
                      "subvisible_span_s": "s", "subvisible_size_m_s2": "m/s^2", "subvisible_kind": "episode|transient"},
            "model": self.cycle.params,
            "per_sample_truth_samples": n_per_sample,
            "impact_size_definition": "largest |recorded acceleration - ideal-joint curve| (chain view, no noise) "
                                      "from the impact to the next one or 10 deg (an episode: its span) on, times "
                                      "the revolution's size factor",
            "accel_noise_rms_m_s2": self.accel_noise_rms(),
            "subvisible_definition": f"contact episodes and transients without a contact whose recorded excess over the "
                                     f"ideal-joint curve is >= {SUBVISIBLE_EXCESS_FRACTION:g} x its peak and >= "
                                     f"{SUBVISIBLE_NOISE_MULTIPLE:g} x accel_noise_rms_m_s2 but below the visibility "
                                     f"threshold (docs/model.md §D13)",
        }
        return arrays, attrs

    def _played_spans(self, name: str, angles_rad: np.ndarray, span_rad: np.ndarray, size_m_s2: np.ndarray,
                      n_samples: int, kind: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Truth arrays ``{name}_t_s, _crank_angle_deg, _span_s, _size_m_s2`` (and ``_kind``) of the cycle's events
        at ``angles_rad`` (their crank rotation ``span_rad``, size m/s²) in samples 0..n_samples-1, played as
        :meth:`_played_events` plays them."""
        order, t, rev, ang, factor, keep = self._played_events(angles_rad, n_samples)
        n_rev = rev.size // max(order.size, 1)
        out = {f"{name}_t_s": t[keep], f"{name}_crank_angle_deg": np.degrees(np.mod(ang[keep], 2 * np.pi)),
               f"{name}_span_s": np.tile(span_rad[order] / self.config.conditions.crank_rad_s, n_rev)[keep],
               f"{name}_size_m_s2": (np.tile(size_m_s2[order], n_rev) * factor)[keep]}
        if kind is not None:
            out[f"{name}_kind"] = np.tile(kind[order], n_rev)[keep].astype("S9")
        return out

    def _played_events(self, angles_rad: np.ndarray, n_samples: int) -> tuple[np.ndarray, ...]:
        """Where the kernel plays events of the cycle at ``angles_rad`` (one per revolution each) in samples
        0..n_samples-1: moved and scaled by their revolution's spread (as it plays the impact part). Returns
        (order of the angles, device time s, revolution, unwrapped crank angle rad, size factor, kept mask), the
        arrays over revolution x event before the mask."""
        period = self.revolution_period_s
        theta, t_table, _ = self._angle_table
        n_rev = int(np.ceil(self.table_time_of(n_samples * SAMPLE_PERIOD_S) / period)) + 2
        wrapped = np.mod(np.asarray(angles_rad, dtype=np.float64), 2 * np.pi)
        order = np.argsort(wrapped)
        phases = wrapped[order]
        rev = np.repeat(np.arange(n_rev), phases.size)
        tau = self._table_time_of_angle(2 * np.pi * rev + np.tile(phases, n_rev))
        r = self._realism
        draws = np.empty((tau.size, 4))
        _kernels().revolution_draws_many(np.floor((tau - r["cut"]) / period).astype(np.int64), r["rev_key"],
                                         _normal_table(), draws)
        if r["spread"] or r["jitter_s"]:
            tau = tau + r["jitter_s"] * draws[:, 1]
            factor = np.exp(r["spread"] * draws[:, 0])
        else:
            factor = np.ones(tau.size)
        t = self.time_of_table_time(tau)
        rev_at = np.floor(tau / period)
        angles = 2 * np.pi * rev_at + np.interp(tau - rev_at * period, t_table, theta)
        keep = (t >= 0) & (t < n_samples * SAMPLE_PERIOD_S)
        return order, t, rev_at, angles, factor, keep

    def impact_sizes_m_s2(self) -> np.ndarray:
        """Size of each of the cycle's impacts (m/s², in the order of ``cycle.impact_angles_rad``): the largest
        |impact part| of the recorded acceleration from 1° before the impact to the next one or 10° on (a contact
        episode: over its span, ``cycle.impact_span_rad``, if the next impact is not sooner)."""
        grid = self.cycle.crank_angle_rad
        part = np.abs(self._cycle_tables["impact"])
        ang = np.mod(np.asarray(self.cycle.impact_angles_rad, dtype=np.float64), 2 * np.pi)
        ahead = np.sort(ang)
        spans = np.asarray(self.cycle.impact_span_rad, dtype=np.float64)
        out = np.empty(ang.size)
        for i, a in enumerate(ang):
            nxt = ahead[(np.searchsorted(ahead, a, side="right")) % ahead.size] if ahead.size > 1 else a + 2 * np.pi
            span = min(np.mod(nxt - a, 2 * np.pi) or 2 * np.pi, spans[i] if spans.size else np.radians(10.0))
            sel = np.mod(grid - a + np.radians(1.0), 2 * np.pi) <= span + np.radians(1.0)
            out[i] = part[sel].max() if sel.any() else 0.0
        return out


def _kernels():
    """The compiled simulator loops (numba, compiled on first use and cached on disk)."""
    from labrig.drivers import _simkernel

    return _simkernel


@functools.cache
def _normal_table() -> np.ndarray:
    return _kernels().normal_quantile_table()
