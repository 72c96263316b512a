"""Identification of the rig's unknowns against every number the thesis reports (docs/model.md §D9).

The model has facts the thesis does not give (:mod:`labrig.rig`, "what the thesis leaves open") and contact
parameters nobody measured. Instead of calibrating one of them on one point, all of them are fitted at once
against all the thesis' reported peaks:

* follower acceleration, ideal joints, steel-5mm: 100 / 250 / 500 m/s² at 277 / 415 / 554 rpm (§5.1.3);
* rigid coupler (steel-5mm), 0.5 mm: 250 / 600 m/s² at 277 / 415 rpm; 1 mm: 400 / 1000 / 1500 (§5.1.3-5);
* flexible couplers, with clearance: steel-2mm 200 / 400 / 800, steel-1.5mm 250 / 500 / 800 (§5.1.6);
  the thesis gives these for "the joint with clearance"; they are compared at 1 mm;
* mid-span strain, ideal joints: aluminium-4mm 50 / 100 / 200 microstrain; steel-1.5mm above 2000 at 554 rpm.

Objective: the mean of squared natural-log ratios model/thesis over the acceleration points (a factor 1.3 off
is 0.26 in log), i.e. every point counts the same in relative terms. The strains are reported beside it (they
depend on no contact parameter; the ideal-joint accelerations depend on none of the fitted parameters either,
they are the kinematics).

Parameters (:class:`RigParameters`): dry friction mu, restitution e, DAQ bandwidth (Hz), gravity on/off and
its direction, crank direction, journal side, accelerometer mass. Discrete facts are enumerated, continuous
ones swept on a grid; the bandwidth acts only on the recording, so every run is viewed through all bandwidths.

Runs go to a process pool on all local cores, or to a Dask cluster (:func:`sweep_executor`, ``labrig model
identify --scheduler ADDRESS``), and are cached on disk (:class:`RunCache`) as they arrive, keyed by the full
description of the run: re-running a sweep computes (submits) only what is new.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import warnings
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from labrig.errors import LabrigError, UsageError
from labrig.rig import (ACCEL_MASS_KG, CRANK_DIRECTION, DAQ_BANDWIDTH_HZ, GRAVITY_ANGLE_RAD, GRAVITY_M_S2,
                        IDENTIFIED_RIG, JOURNAL_ON, NOMINAL_SPEEDS_RPM, SAMPLE_RATE_HZ)

from .contact import RIG_FRICTION, RIG_RESTITUTION

_S1, _S2, _S3 = NOMINAL_SPEEDS_RPM  # 277, 415, 554 rpm

#: (kind, coupler, clearance_mm, speed_rpm, thesis value, where in the thesis)
THESIS_POINTS: tuple[tuple[str, str, float, float, float, str], ...] = (
    ("accel", "steel-5mm", 0.0, _S1, 100.0, "§5.1.3 Fig. 49"),
    ("accel", "steel-5mm", 0.0, _S2, 250.0, "§5.1.3 Fig. 49"),
    ("accel", "steel-5mm", 0.0, _S3, 500.0, "§5.1.3 Fig. 49"),
    ("accel", "steel-5mm", 0.5, _S1, 250.0, "§5.1.4 Fig. 51"),
    ("accel", "steel-5mm", 0.5, _S2, 600.0, "§5.1.4 Fig. 52"),
    ("accel", "steel-5mm", 1.0, _S1, 400.0, "§5.1.4 Fig. 51"),
    ("accel", "steel-5mm", 1.0, _S2, 1000.0, "§5.1.4 Fig. 52"),
    ("accel", "steel-5mm", 1.0, _S3, 1500.0, "§5.1.4 Fig. 53"),
    ("accel", "steel-2mm", 1.0, _S1, 200.0, "§5.1.6 Fig. 60"),
    ("accel", "steel-2mm", 1.0, _S2, 400.0, "§5.1.6 Fig. 60"),
    ("accel", "steel-2mm", 1.0, _S3, 800.0, "§5.1.6 Fig. 60"),
    ("accel", "steel-1.5mm", 1.0, _S1, 250.0, "§5.1.5 Fig. 57"),
    ("accel", "steel-1.5mm", 1.0, _S2, 500.0, "§5.1.5 Fig. 57"),
    ("accel", "steel-1.5mm", 1.0, _S3, 800.0, "§5.1.5 Fig. 57"),
    ("strain", "aluminium-4mm", 0.0, _S1, 50.0, "§4.1.1 Fig. 30"),
    ("strain", "aluminium-4mm", 0.0, _S2, 100.0, "§4.1.1 Fig. 30"),
    ("strain", "aluminium-4mm", 0.0, _S3, 200.0, "§4.1.1 Fig. 30"),
    ("strain", "steel-1.5mm", 0.0, _S3, 2000.0, "§4.2.4 (a lower bound: 'high values')"),
)

#: bumped when the model's equations change (part of every cache key)
MODEL_VERSION = 1
#: bandwidths every run is viewed through (Hz): 0.4 fs and below
BANDWIDTHS_HZ: tuple[float, ...] = tuple(sorted({500.0, 600.0, 700.0, 800.0, 900.0, 1000.0, 1300.0,
                                                 0.4 * SAMPLE_RATE_HZ, DAQ_BANDWIDTH_HZ}))


@dataclass(frozen=True)
class RigParameters:
    """One candidate description of the rig (what the thesis does not state; labrig.rig has the defaults)."""

    friction: float = RIG_FRICTION
    restitution: float = RIG_RESTITUTION
    gravity_m_s2: float = GRAVITY_M_S2
    gravity_angle_rad: float = GRAVITY_ANGLE_RAD
    direction: int = CRANK_DIRECTION
    journal_on: str = JOURNAL_ON
    accel_mass_kg: float = ACCEL_MASS_KG

    @classmethod
    def identified(cls) -> "RigParameters":
        """labrig.rig.IDENTIFIED_RIG as parameters (its bandwidth is separate: IDENTIFIED_RIG["bandwidth_hz"])."""
        r = IDENTIFIED_RIG
        return cls(r["friction"], r["restitution"], r["gravity_m_s2"], r["gravity_angle_rad"], r["direction"],
                   r["journal_on"], r["accel_mass_kg"])


def run_point(params: RigParameters, coupler: str, clearance_mm: float, speed_rpm: float) -> dict:
    """Peak recorded acceleration (per bandwidth) and peak strain of one condition (plain floats)."""
    from .contact import rig_contact_law
    from .mechanism import default_mechanism
    from .response import daq_view, steady_state_cycle

    mech = default_mechanism(coupler, g=params.gravity_m_s2, gravity_angle=params.gravity_angle_rad)
    law = rig_contact_law(friction=params.friction, restitution=params.restitution)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cyc = steady_state_cycle(speed_rpm, clearance_mm, coupler, mech, law=law, direction=params.direction,
                                 journal_on=params.journal_on, accel_mass_kg=params.accel_mass_kg)
    a = cyc.follower_accel_m_s2
    peaks = {f"{bw:.0f}": float(np.abs(daq_view(a, speed_rpm, bandwidth_hz=bw) if clearance_mm else a).max())
             for bw in BANDWIDTHS_HZ}
    return {"accel_peak_m_s2": peaks, "strain_peak_microstrain": float(np.abs(cyc.strain_top_microstrain).max()),
            "impacts": int(cyc.impact_angles_rad.size),
            "impact_angles_deg": [float(x) for x in np.degrees(cyc.impact_angles_rad)]}


def _conditions() -> list[tuple[str, float, float]]:
    return sorted({(c, cl, rpm) for _, c, cl, rpm, _, _ in THESIS_POINTS})


class RunCache:
    """Runs on disk, one JSON file per (parameters, condition); ``None`` directory = in memory only."""

    def __init__(self, directory: str | Path | None = None):
        self.dir = Path(directory) if directory is not None else None
        self.mem: dict[str, dict] = {}
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)

    @staticmethod
    def key(params: RigParameters, cond: tuple[str, float, float]) -> str:
        """The full description of a run: candidate, condition, and the model it runs (mechanism with its
        coupler and modes, contact law defaults, bandwidth list) — a changed model never reads stale runs."""
        from .contact import rig_contact_law
        from .mechanism import default_mechanism

        c, cl, rpm = cond
        # the ideal joint does not see the contact, journal side or restitution: share its runs
        p = asdict(params)
        if cl == 0.0:
            p.update(friction=0.0, restitution=0.0, journal_on="-")
        model = [repr(default_mechanism(c)), repr(rig_contact_law()), BANDWIDTHS_HZ, MODEL_VERSION]
        return hashlib.sha1(json.dumps([p, c, cl, rpm, model], sort_keys=True, default=str).encode()).hexdigest()[:20]

    def get(self, k: str) -> dict | None:
        if k in self.mem:
            return self.mem[k]
        if self.dir is not None and (self.dir / f"{k}.json").exists():
            self.mem[k] = json.loads((self.dir / f"{k}.json").read_text())
            return self.mem[k]
        return None

    def put(self, k: str, value: dict) -> None:
        self.mem[k] = value
        if self.dir is not None:
            tmp = self.dir / f".{k}.{os.getpid()}.tmp"
            tmp.write_text(json.dumps(value))
            tmp.replace(self.dir / f"{k}.json")


def _job(args):
    params, cond = args
    return run_point(params, *cond)


#: how long ``--scheduler`` waits for the Dask scheduler to answer (s)
CONNECT_TIMEOUT_S = 5.0


@contextmanager
def sweep_executor(workers: int | None = None, scheduler: str | None = None,
                   connect_timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Executor | None]:
    """Where a sweep's runs go: the Dask cluster whose scheduler is at ``scheduler`` (e.g. ``tcp://host:8786``;
    its workers need labrig installed), else a pool of ``workers`` local processes (default: all cores), else
    (``workers=1``) None: this process. Open one for several sweeps and pass it as their ``executor``. The
    cluster's workers (those connected when it opens) must compute the same model as this process.

    Raises :class:`~labrig.errors.UsageError` (one line) when distributed is not installed or the scheduler
    does not answer within ``connect_timeout_s`` seconds (nothing has run then), and
    :class:`~labrig.errors.LabrigError` when the scheduler goes away during a sweep (the runs that arrived
    before are cached).
    """
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        if n <= 1:
            yield None
        else:
            with ProcessPoolExecutor(max_workers=n) as pool:
                yield pool
        return
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask's distributed, which is not installed: "
                         "pip install 'labrig[cluster]'") from None
    try:
        client = Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--scheduler {scheduler!r} is not a scheduler address ({exc}); give tcp://HOST:PORT") from None
    except (OSError, TimeoutError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise UsageError(f"cannot reach the Dask scheduler at {scheduler!r} within {connect_timeout_s:g} s "
                         f"({reason}); check the address (tcp://HOST:PORT) and that the scheduler runs") from None
    try:
        _check_workers(client, scheduler)
        yield client.get_executor()
    except Exception as exc:  # noqa: BLE001 - re-raised unless the scheduler is gone: then whatever a future
        # raised (CancelledError, OSError, or under load an internal error of distributed's) is that loss
        if client.status == "running" or isinstance(exc, LabrigError):
            raise
        raise LabrigError(f"lost the Dask scheduler at {scheduler!r} during the sweep ({type(exc).__name__}); the "
                          "runs that arrived are cached: run the same command again to go on") from None
    finally:
        client.close()


def _model_fingerprint() -> str:
    """The cache key of one run: it holds the model's description (mechanism, contact law, bandwidths, model
    version), so two installations that agree on it compute the same runs."""
    return RunCache.key(RigParameters(), ("steel-5mm", 1.0, NOMINAL_SPEEDS_RPM[0]))


def _check_workers(client, scheduler: str) -> None:
    """Refuse (UsageError) a cluster whose workers cannot run labrig or run another model than this process:
    their runs would enter the cache under this model's keys."""
    try:
        seen = client.run(_model_fingerprint)
    except ImportError as exc:
        raise UsageError(f"the Dask workers at {scheduler!r} cannot run labrig ({exc}); install labrig on them") \
            from None
    other = sorted(w for w, fp in seen.items() if fp != _model_fingerprint())
    if other:
        raise UsageError(f"{len(other)} of the {len(seen)} Dask worker(s) at {scheduler!r} run another labrig model "
                         f"than this one (e.g. {other[0]}); install the same labrig on them")


def sweep(candidates: Sequence[RigParameters], cache: RunCache | None = None, workers: int | None = None,
          executor: Executor | None = None,
          progress: Callable[[int, int], None] | None = None) -> dict[RigParameters, dict]:
    """Run every thesis condition for every candidate (cached).

    Parameters
    ----------
    candidates : the rig descriptions to run
    cache : where runs are kept (default: in memory); a run already in it is neither computed nor submitted
    workers : local processes when no ``executor`` is given (default: all cores; 1 = this process)
    executor : where the runs go (a :class:`concurrent.futures.Executor`: a local process pool, or a Dask
        cluster's ``Client.get_executor()``; :func:`sweep_executor` opens either)
    progress : ``progress(done, total)`` with the number of runs to compute (not cached), called with 0
        before the first and after each run as it arrives (is cached)

    Returns
    -------
    {candidate: {condition: run}}; a run that fails stops the sweep, the runs that arrived before it stay
    cached.
    """
    cache = cache or RunCache()
    conds = _conditions()
    todo: dict[str, tuple[RigParameters, tuple[str, float, float]]] = {}
    for p in candidates:
        for cond in conds:
            k = cache.key(p, cond)
            if k not in todo and cache.get(k) is None:
                todo[k] = (p, cond)
    if todo:
        if executor is None and len(todo) > 1:
            with sweep_executor(workers) as ex:
                _compute(todo, cache, ex, progress)
        else:
            _compute(todo, cache, executor, progress)
    return {p: {cond: cache.get(cache.key(p, cond)) for cond in conds} for p in candidates}


def _compute(todo: dict, cache: RunCache, executor: Executor | None,
             progress: Callable[[int, int], None] | None) -> None:
    """Every run of ``todo`` ({key: job}) into ``cache`` as it arrives (in this process when no executor)."""
    tick = progress or (lambda done, total: None)
    tick(0, len(todo))
    if executor is None:
        for i, (k, job) in enumerate(todo.items()):
            cache.put(k, _job(job))
            tick(i + 1, len(todo))
        return
    futures = {executor.submit(_job, job): k for k, job in todo.items()}
    try:
        for i, f in enumerate(as_completed(futures)):
            cache.put(futures[f], f.result())
            tick(i + 1, len(todo))
    finally:
        for f in futures:
            f.cancel()


@dataclass
class Evaluation:
    """Residuals of one candidate at one bandwidth."""

    params: RigParameters
    bandwidth_hz: float
    objective: float                  # mean squared log ratio over the acceleration points
    points: list[dict]                # every thesis point: model, thesis, ratio
    worst_ratio: float                # the acceleration point furthest from the thesis (max(r, 1/r))
    ordering_ok: bool                 # peaks grow with speed and clearance; flexible below rigid


def evaluate(params: RigParameters, runs: dict, bandwidth_hz: float) -> Evaluation:
    """Score one candidate's runs against every thesis point (see the module docstring for the objective)."""
    bw = f"{bandwidth_hz:.0f}"
    points, logs = [], []
    for kind, c, cl, rpm, ref, where in THESIS_POINTS:
        r = runs[(c, cl, rpm)]
        model = r["accel_peak_m_s2"][bw] if kind == "accel" else r["strain_peak_microstrain"]
        ratio = model / ref
        points.append({"kind": kind, "coupler": c, "clearance_mm": cl, "speed_rpm": rpm, "thesis": ref,
                       "model": model, "ratio": ratio, "where": where})
        if kind == "accel":
            logs.append(math.log(ratio))
    acc = {(p["coupler"], p["clearance_mm"], p["speed_rpm"]): p["model"] for p in points if p["kind"] == "accel"}
    ok = all(acc[c, cl, _S1] < acc[c, cl, _S2] < acc.get((c, cl, _S3), math.inf)
             for c, cl in {(k[0], k[1]) for k in acc})
    ok &= all(acc["steel-5mm", 0.0, s] < acc["steel-5mm", 0.5, s] < acc["steel-5mm", 1.0, s] for s in (_S1, _S2))
    ok &= all(acc[f, 1.0, s] < acc["steel-5mm", 1.0, s] for f in ("steel-2mm", "steel-1.5mm")
              for s in NOMINAL_SPEEDS_RPM)
    logs_a = np.array(logs)
    return Evaluation(params, bandwidth_hz, float(np.mean(logs_a**2)), points, float(np.exp(np.abs(logs_a).max())),
                      bool(ok))


def candidate_grid(friction: Iterable[float] = (0.05, 0.1, 0.2, 0.33, 0.5),
                   restitution: Iterable[float] = (0.3, 0.5, 0.8),
                   gravity: Iterable[tuple[float, float]] = ((0.0, -math.pi / 2), (9.81, -math.pi / 2),
                                                              (9.81, math.pi / 2)),
                   direction: Iterable[int] = (1, -1), journal_on: Iterable[str] = ("coupler", "follower"),
                   accel_mass_kg: Iterable[float] = (0.0,)) -> list[RigParameters]:
    """Every combination of the given values."""
    return [RigParameters(mu, e, g, ga, d, j, ma) for mu, e, (g, ga), d, j, ma in
            itertools.product(friction, restitution, gravity, direction, journal_on, accel_mass_kg)]


def identify(candidates: Sequence[RigParameters], cache: RunCache | None = None, workers: int | None = None,
             executor: Executor | None = None,
             progress: Callable[[int, int], None] | None = None) -> list[Evaluation]:
    """Sweep the candidates (:func:`sweep`'s arguments) and score each through every bandwidth; best first."""
    runs = sweep(candidates, cache, workers, executor, progress)
    evals = [evaluate(p, runs[p], bw) for p in candidates for bw in BANDWIDTHS_HZ]
    return sorted(evals, key=lambda e: e.objective)


def identify_two_stage(cache: RunCache | None = None, workers: int | None = None, executor: Executor | None = None,
                       friction: Sequence[float] = (0.05, 0.1, 0.2, 0.33, 0.5),
                       restitution: Sequence[float] = (0.3, 0.5, 0.8), n_facts: int = 3,
                       progress: Callable[[int, int], None] | None = None) -> list[Evaluation]:
    """Stage 1: every combination of the discrete facts (gravity off / on down / on up, crank direction,
    journal side) at two frictions; stage 2: the ``n_facts`` best combinations on the full friction x
    restitution grid. Returns all evaluations, best first."""
    stage1 = identify(candidate_grid(friction=(0.1, 0.33), restitution=(0.5,)), cache, workers, executor,
                      progress)
    facts = []
    for e in stage1:
        f = (e.params.gravity_m_s2, e.params.gravity_angle_rad, e.params.direction, e.params.journal_on)
        if f not in facts:
            facts.append(f)
        if len(facts) == n_facts:
            break
    cands = [RigParameters(mu, r, g, ga, d, j) for (g, ga, d, j) in facts for mu in friction for r in restitution]
    evals = identify(cands, cache, workers, executor, progress) + stage1
    return sorted(evals, key=lambda e: e.objective)


def sensitivities(best: Evaluation, cache: RunCache | None = None, workers: int | None = None,
                  rel_step: float = 0.2, executor: Executor | None = None,
                  progress: Callable[[int, int], None] | None = None) -> dict[str, dict]:
    """d(log peak)/d(log parameter) of every acceleration point and of the objective, by central differences
    of ``rel_step`` around the best candidate, for the continuous parameters (friction, restitution,
    bandwidth). A parameter whose every point sensitivity is below 0.05 is undetermined by the data."""
    p0 = best.params
    out = {}
    for name in ("friction", "restitution"):
        v = getattr(p0, name)
        lo, hi = replace(p0, **{name: v * (1 - rel_step)}), replace(p0, **{name: min(v * (1 + rel_step), 1.0)})
        runs = sweep([lo, hi], cache, workers, executor, progress)
        e_lo, e_hi = evaluate(lo, runs[lo], best.bandwidth_hz), evaluate(hi, runs[hi], best.bandwidth_hz)
        dlog = math.log(getattr(hi, name) / getattr(lo, name))
        out[name] = _sens(e_lo, e_hi, dlog)
    # bandwidth: neighbours on the bandwidth list
    bws = sorted(BANDWIDTHS_HZ)
    i = bws.index(best.bandwidth_hz)
    lo_bw, hi_bw = bws[max(i - 1, 0)], bws[min(i + 1, len(bws) - 1)]
    runs = sweep([p0], cache, workers, executor, progress)
    out["bandwidth_hz"] = _sens(evaluate(p0, runs[p0], lo_bw), evaluate(p0, runs[p0], hi_bw),
                                math.log(hi_bw / lo_bw) if hi_bw != lo_bw else math.nan)
    return out


def _sens(lo: Evaluation, hi: Evaluation, dlog: float) -> dict:
    pts = {}
    for a, b in zip(lo.points, hi.points):
        if a["kind"] != "accel":
            continue
        pts[f"{a['coupler']} {a['clearance_mm']:g}mm {a['speed_rpm']:g}"] = \
            math.log(b["model"] / a["model"]) / dlog if dlog else math.nan
    vals = np.array([v for v in pts.values() if math.isfinite(v)])
    return {"points": pts, "objective_change": hi.objective - lo.objective,
            "max_abs": float(np.abs(vals).max()) if vals.size else math.nan,
            "determined": bool(vals.size and np.abs(vals).max() >= 0.05)}


def report(evals: Sequence[Evaluation], top: int = 5) -> str:
    """Text table: the best candidates, then every point of the best one."""
    lines = ["rank objective worst  order  mu    e     g     g_dir  dir journal   bandwidth"]
    for i, e in enumerate(evals[:top]):
        p = e.params
        lines.append(f"{i + 1:4d} {e.objective:9.4f} {e.worst_ratio:5.2f}  {'ok ' if e.ordering_ok else 'NO '}  "
                     f"{p.friction:5.2f} {p.restitution:4.2f} {p.gravity_m_s2:5.2f} {math.degrees(p.gravity_angle_rad):6.0f} "
                     f"{p.direction:+d}  {p.journal_on:9s} {e.bandwidth_hz:6.0f} Hz")
    b = evals[0]
    lines.append("")
    lines.append("point (best)                          thesis    model   ratio")
    for q in b.points:
        unit = "m/s²" if q["kind"] == "accel" else "µε"
        lines.append(f"{q['kind']:6s} {q['coupler']:12s} {q['clearance_mm']:3.1f} mm {q['speed_rpm']:4.0f} rpm "
                     f"{q['thesis']:7.0f} {q['model']:8.0f} {q['ratio']:6.2f}  {unit}")
    return "\n".join(lines)


def sensitivity_lines(sens: dict[str, dict]) -> list[str]:
    """One line per parameter of :func:`sensitivities`: its largest effect and whether the data decides it.

    >>> sensitivity_lines({"friction": {"max_abs": 1.2, "determined": True, "objective_change": 0.01}})
    ['sensitivity friction: max |dlog peak/dlog p| = 1.200 (determined), objective change +0.0100']
    """
    return [f"sensitivity {k}: max |dlog peak/dlog p| = {v['max_abs']:.3f} "
            f"({'determined' if v['determined'] else 'UNDETERMINED'}), objective change {v['objective_change']:+.4f}"
            for k, v in sens.items()]


def as_json(evals: Sequence[Evaluation], sens: dict[str, dict], top: int = 10) -> dict:
    """The ``top`` best candidates (parameters, bandwidth, objective, every point) and the sensitivities."""
    return {"best": [asdict(e.params) | {"bandwidth_hz": e.bandwidth_hz, "objective": e.objective,
                                         "worst_ratio": e.worst_ratio, "ordering_ok": e.ordering_ok,
                                         "points": e.points} for e in evals[:top]],
            "sensitivities": sens}
