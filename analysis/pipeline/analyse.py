"""One pass over a session (:func:`analyse_session`); the impacts figure is :func:`labrig.analysis.plots.plot_impacts`.

:func:`analyse_session` checks what the session offers, streams it through
:mod:`labrig.analysis.pipeline.streaming` and hands the accumulated state to
:mod:`labrig.analysis.pipeline.summary`; :mod:`labrig.analysis.pipeline.conditions` supplies the conditions
and the model's predictions.
"""
from __future__ import annotations

import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from labrig.analysis.pipeline.conditions import _conditions_for_analysis, _ideal_joint_curve, _impact_truth, \
    _predictions, clearance_model
from labrig.analysis.pipeline.params import PipelineParams
from labrig.analysis.pipeline.result import SessionAnalysis
from labrig.analysis.pipeline.streaming import ChannelPlan, ChunkReader, IdealBaseline, ImpactCollector, \
    RevolutionAccumulator
from labrig.analysis.pipeline.summary import classify, crank_summary, drop_edges, masked_zones, quality_summary, \
    score_against_truth, speed_summary, strain_summary, torque_summary
from labrig.analysis.session_meta import session_kind
from labrig.analysis.signals.cycles import clean_index_pulses
from labrig.errors import AnalysisError, LabrigError, UsageError


def _open(path_or_reader):
    if hasattr(path_or_reader, "read") and hasattr(path_or_reader, "channels"):
        return path_or_reader, False
    from labrig.session import open_session

    # one sequential pass reads every HDF5 chunk once: no chunk cache (h5py's 8 MB per channel filled over the
    # first ~25 min of a session: +32 MB of peak RSS at 1 h that a 6-min session does not reach)
    return open_session(path_or_reader, chunk_cache_bytes=0), True


#: channel samples per chunk when ``chunk_samples`` is not given: 2**17 samples of the 4 channels of a full
#: analysis (32 s), 2**18 of the 2 (acceleration, tachometer) of ``impacts_only`` — the same memory, and half the
#: per-chunk work for the impacts alone (docs/analysis.md §6)
CHUNK_CHANNEL_SAMPLES = 1 << 19


def analyse_session(path_or_reader, *, chunk_samples: int | None = None, params: PipelineParams | None = None,
                    threads: int | None = None) -> SessionAnalysis:
    """Analyse a session in chunks (see the module docstring).

    Parameters
    ----------
    path_or_reader : str, Path or SessionReader-like
    chunk_samples : int, optional
        Samples read per chunk (bounds memory; the result does not depend on it, except crank angles in the
        last digits: ~1e-11 deg, the speed integral starting at each buffer). Default
        ``CHUNK_CHANNEL_SAMPLES`` divided by the channels the analysis reads, at least 2**17: 2**17 (32 s) for
        a full analysis (peak RSS ~256 MB for a 1 h session, docs/analysis.md §6), 2**18 for ``impacts_only``.
    params : PipelineParams
    threads : int, optional
        Threads of the pass: the impact detector (its segments on ``threads`` threads) beside the per-revolution
        reductions. The result does not depend on it, bit for bit. Default: 2 if the machine has 2 cores or
        more, else 1 (``1``: everything on the calling thread).

    Returns
    -------
    SessionAnalysis

    Raises
    ------
    SessionFormatError
        The file is not a readable session.
    AnalysisError
        The session lacks what the analysis needs (accel channel, index pulses...).
    """
    params = params or PipelineParams()
    if chunk_samples is not None and chunk_samples < 1024:
        raise UsageError(f"chunk_samples must be >= 1024, got {chunk_samples}")
    reader, owned = _open(path_or_reader)
    try:
        return _analyse(reader, chunk_samples, params, _threads(threads))
    finally:
        if owned:
            reader.close()


def _threads(threads: int | None) -> int:
    if threads is None:
        return 2 if (os.cpu_count() or 1) >= 2 else 1
    if int(threads) < 1:
        raise UsageError(f"threads must be >= 1, got {threads}")
    return int(threads)


def _analyse(reader, chunk_samples: int | None, p: PipelineParams, threads: int) -> SessionAnalysis:
    channels = dict(reader.channels)
    n_total = int(reader.n_samples)
    fs = 1.0 / float(reader.sample_period_s)
    path = str(getattr(reader, "path", ""))
    if "accel" not in channels:
        raise AnalysisError(f"{path}: no 'accel' channel (have {', '.join(channels)}); cannot detect impacts")
    try:
        raw_pulses = np.asarray(reader.events("crank_index"), dtype=np.int64)
    except LabrigError as exc:
        raise AnalysisError(f"{path}: no crank index pulses ({exc}); record with the tachometer connected") from exc
    pulses, missed, spurious = clean_index_pulses(raw_pulses)
    if pulses.size < 2:
        raise AnalysisError(f"{path}: {pulses.size} crank index pulse(s); need at least 2 (record more than one revolution)")
    gaps = np.asarray(reader.gaps, dtype=np.int64).reshape(-1, 2)
    recorded, model_conditions, speed_notes = _conditions_for_analysis(reader, path, pulses, fs)
    plan = ChannelPlan.for_channels(channels, p)
    p, baseline = _with_baseline(p, model_conditions, pulses)
    # before the chunked pass: the model's memory (numba) must not stack on the pass's (forked child if it can)
    model = clearance_model(model_conditions) if p.model_comparison else None

    collector = ImpactCollector(fs, p.impacts, threads=threads)
    if chunk_samples is None:
        chunk_samples = max(CHUNK_CHANNEL_SAMPLES // max(len(plan.names), 1), 1 << 17)
    source = ChunkReader(reader, plan.names, channels, gaps, int(chunk_samples))
    acc = RevolutionAccumulator(plan, p, pulses, fs, plan.initial_strain_zero(channels, p), collector)
    try:
        _pass(source, collector, acc, baseline, threads)
    finally:
        collector.stream.close()  # its threads, also when the pass stopped early
    acc.process(final=True)
    collector.date()

    edge = int(round(p.edge_guard_s * fs))
    transients, n_edge_dropped = drop_edges(collector.table(pulses, fs), n_total, edge)
    masked = masked_zones(gaps, collector.stream.guard_samples)
    acc_rev = acc.revolution_table()
    impacts, counts, summary = classify(transients, acc_rev, masked, p)
    crank_info = crank_summary(raw_pulses, pulses, missed, spurious, len(acc_rev), fs, acc.angle_mode)
    quality = quality_summary(gaps, n_total, source, acc, acc_rev, collector.stream.guard_samples / fs,
                              n_edge_dropped, summary["n_unknown"], getattr(reader, "status", None),
                              len(missed), len(spurious))
    predictions = _predictions(model_conditions, summary, p, model)
    predictions["notes"][:0] = speed_notes["notes"]
    crank_info["model_speed_rpm"] = model_conditions.get("speed_rpm")
    crank_info["model_speed_source"] = speed_notes["source"]
    score, truth_impacts, truth_deg = score_against_truth(_impact_truth(reader), impacts, fs, n_total, edge, masked, p)
    if truth_deg is not None:
        predictions["truth_deg"] = truth_deg
    return SessionAnalysis(
        path=path, conditions=recorded.as_dict(), simulated=bool(getattr(reader, "simulated", False)),
        n_samples=n_total, sample_period_s=float(reader.sample_period_s), channels=list(channels), crank=crank_info,
        impacts=impacts, impacts_per_revolution_counts=counts, impact_summary=summary, score=score,
        predictions=predictions, strain=strain_summary(acc, plan, channels, p), torque=torque_summary(acc, plan, p),
        speed=speed_summary(acc), quality=quality, profiles={k: v.result() for k, v in acc.profiles.items() if v.n},
        revolutions_accel=np.asarray(acc.kept_rev) if acc.kept_rev else np.zeros((0, p.n_bins)), params=p,
        truth_impacts=truth_impacts, transients=transients, warnings=speed_notes["warnings"],
        kind=session_kind({"simulated": getattr(reader, "simulated", False),
                           "transport_urls": getattr(reader, "transport_urls", [])}),
    )


def _pass(source: ChunkReader, collector: ImpactCollector, acc: RevolutionAccumulator,
          baseline: IdealBaseline | None, threads: int) -> None:
    """The chunked pass: each chunk to the detector and to the per-revolution reductions.

    ``threads > 1``: the detector on a thread of its own, up to a chunk ahead: while it searches chunk k (and
    k + 1 waits in its queue), this thread reads chunk k + 1 and reduces the revolutions of chunk k. An impact
    is dated once both have seen its samples, with the detector's mark taken with it, so the result is the
    one-thread result."""
    with ThreadPoolExecutor(1, thread_name_prefix="labrig-detector") if threads > 1 else _InThread() as detector:
        searching: deque[Future] = deque()
        try:
            chunks = source.chunks()
            chunk = next(chunks, None)
            while chunk is not None:
                lo, hi, data, gap_mask = chunk
                searching.append(detector.submit(collector.detect, data["accel"],
                                                 baseline.at(lo, hi) if baseline is not None else None, gap_mask))
                chunk = next(chunks, None)  # in sample order still: the reader's state does not depend on the rest
                acc.append(data, gap_mask)
                # the impacts of the chunk before (this one's are searched meanwhile); all of them at the end
                while searching and (len(searching) > 1 or searching[0].done() or chunk is None):
                    found, emitted_up_to = searching.popleft().result()
                    collector.keep(found)
                    collector.date(emitted_up_to)
        finally:  # a failure: no search of a chunk still waiting in the queue
            for queued in searching:
                queued.cancel()
    collector.close()


class _InThread:
    """An executor that runs each call at once, on the calling thread (``threads=1``)."""

    def __enter__(self) -> "_InThread":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def submit(self, fn, *args) -> Future:
        done: Future = Future()
        done.set_result(fn(*args))
        return done


def _with_baseline(p: PipelineParams, model_conditions: dict, pulses: np.ndarray
                   ) -> tuple[PipelineParams, IdealBaseline | None]:
    """``p.ideal_joint_baseline``: the ideal-joint curve as the detector's baseline, and its peak |a| as
    ``impacts.ideal_peak_m_s2`` unless given (the result records the scale used)."""
    ideal = _ideal_joint_curve(model_conditions) if p.ideal_joint_baseline else None
    if ideal is None:
        return p, None
    if p.impacts.ideal_peak_m_s2 is None:
        p = replace(p, impacts=replace(p.impacts, ideal_peak_m_s2=ideal[2]))
    return p, IdealBaseline(ideal[1], pulses)
