"""Score the impact detector on labrig's realistic simulator (drivers/simulator.py with its realism on).

Used by tests/test_sim_scores.py (a subset by default, the grid with ``-m slow``) and by
benchmarks/score_simulator.py (the tables of docs/analysis.md §2.2, "Realistic simulator").

A session is recorded through the wire protocol from ``sim://`` (``rate=max``), frame loss made by the
simulator's bit flips (``corrupt``: one flipped bit loses its frame to the CRC), analysed with
``analyse_session`` (model-free defaults) and scored against the simulator's ground truth: precision over every
detection (against every truth impact the analysed samples can show) but those that fall on a visible transient
without a contact, which the truth lists apart (``transient_*``, docs/model.md §D12; counted in their own
column; and likewise those on the events below the visibility rule that the record still shows, ``subvisible_*``,
§D13), recall over the truth impacts at least ``SNR_MIN`` x the recorded white noise rms (sensor + ADC noise).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from labrig.acquisition import acquire
from labrig.analysis.pipeline import PipelineParams, analyse_session
from labrig.analysis.pipeline.conditions import truth_neutral
from labrig.analysis.signals.impact_clusters import score_impacts
from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.rig import Conditions
from labrig.session import open_session

FS = 1 / 244e-6
PARAMS = PipelineParams(model_comparison=False, cycle_profiles=False)
#: recall counts the truth impacts at least this many times the noise rms (issue 11, "Must show")
SNR_MIN = 10.0
#: bytes of one 32-sample DATA frame on the wire (COBS-encoded), for the per-byte bit-flip probability
FRAME_BYTES = 345


def corrupt_for_frame_loss(loss: float) -> float:
    """Per-byte bit-flip probability that loses ``loss`` of the frames."""
    return float(-np.log1p(-loss) / FRAME_BYTES) if loss > 0 else 0.0


def score_session(directory: Path, speed: float, clearance: float, coupler: str = "steel-5mm", *,
                  loss: float = 0.0, duration_s: float = 20.0, seed: int = 1, **sim) -> dict:
    """Record, analyse and score one realistic simulated session; returns one table row (dict)."""
    tag = "_".join(f"{k}{v}" for k, v in sorted(sim.items()))
    path = Path(directory) / f"r_{coupler}_{speed}_{clearance}_{loss}_{seed}_{tag}.h5"
    options = {"corrupt": corrupt_for_frame_loss(loss), **sim}
    acquire(simulate=True, rate="max", n_samples=int(duration_s * FS), speed_rpm=speed, clearance_mm=clearance,
            coupler=coupler, output=path, seed=seed, sim_options=options)
    a = analyse_session(path, params=PARAMS)
    noise = RigSignals(SimConfig(conditions=Conditions(speed, clearance, coupler), seed=seed, **sim)).accel_noise_rms()
    with open_session(path) as s:
        truth = s.truth
        lost = float(s.gaps[:, 1].sum() / s.n_samples) if len(s.gaps) else 0.0
    t_all = np.asarray(truth["impact_t_s"], dtype=float)
    size_all = np.asarray(truth["impact_size_m_s2"], dtype=float)
    kept = a.truth_impacts["t_s"] if a.truth_impacts is not None else np.zeros(0)
    size = size_all[np.searchsorted(t_all, kept)] if kept.size else np.zeros(0)
    # a detection of a visible transient without a contact or of an event below the visibility rule (listed apart
    # in the truth: recorded, not required) is neither a found impact nor a false one; counted apart (as the
    # analysis' own score does)
    neutral = truth_neutral(truth)
    every = score_impacts(a.impacts.t_s, kept, tolerance_s=PARAMS.score_tolerance_s, neutral=neutral)
    n_counted = len(a.impacts) - every["n_on_neutral"]
    big = kept[size >= SNR_MIN * noise]
    matched_true = every["pairs"][:, 1] if every["pairs"].size else np.zeros(0, dtype=np.int64)
    found_big = np.isin(kept[matched_true], big).sum() if big.size else 0
    n_rev = a.crank["n_revolutions"]
    return {
        "coupler": coupler, "speed": speed, "clearance": clearance, "loss": loss, "lost": lost, "noise": noise,
        "n_rev": n_rev, "kept_fraction": a.quality["revolutions_kept_fraction"],
        "n_true": int(kept.size), "n_big": int(big.size), "n_detected": len(a.impacts),
        "precision": every["precision"],
        "recall": float(found_big / big.size) if big.size else 1.0, "recall_all": every["recall"],
        "n_transient_true": int(np.size(truth.get("transient_t_s", []))),
        "n_subvisible_true": int(np.size(truth.get("subvisible_t_s", []))), "n_on_transient": every["n_on_neutral"],
        "false_per_10_rev": 10 * (n_counted - every["matched"]) / max(n_rev, 1),
        "size_min": float(size.min()) if size.size else float("nan"),
        "clusters": [(c["angle_deg"], c["size_median_m_s2"], c["per_revolution"])
                     for c in a.impact_summary["clusters"]],
        "pulses_missed": a.quality["index_pulses_missed"], "pulses_spurious": a.quality["index_pulses_spurious"],
    }


def _neutral_true(row: dict) -> str:
    """The truth's neutral events of a row: its transients, ``+ n`` sub-visible ones when it has any."""
    n_sub = row.get("n_subvisible_true", 0)
    return f"{row['n_transient_true']}" + (f" + {n_sub}" if n_sub else "")


def markdown(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    out = ["| coupler | rpm | clearance (mm) | frame loss | samples lost | revolutions kept | pulses missed / "
           "spurious (repaired) | truth impacts (≥ 10× noise) | detected | on neutral events (truth transients + sub-visible) | "
           "precision | "
           "recall (≥ 10× noise) | false per 10 rev | clusters (angle °, size m/s², rate/rev) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cl = "; ".join(f"{a:.1f}°, {s:.0f}, {p:.2f}" for a, s, p in r["clusters"]) or "–"
        out.append(f"| {r['coupler']} | {r['speed']:g} | {r['clearance']:g} | {r.get('loss_label') or format(r['loss'], '.0%')} | {r['lost']:.2%} | "
                   f"{r['kept_fraction']:.1%} | {r['pulses_missed']} / {r['pulses_spurious']} | "
                   f"{r['n_true']} ({r['n_big']}) | {r['n_detected']} | {r['n_on_transient']} ({_neutral_true(r)}) | "
                   f"{r['precision']:.3f} | {r['recall']:.3f} | "
                   f"{r['false_per_10_rev']:.2f} | {cl} |")
    return "\n".join(out)
