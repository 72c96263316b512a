"""``labrig reproduce``: the thesis' campaign, simulated, recorded, analysed and held against the thesis.

Every condition of the thesis (5 couplers x 0 / 0.5 / 1.0 mm x 277 / 415 / 554 rpm, :data:`FULL_CONDITIONS`)
is recorded from the simulated rig (a ``sim://`` URL at ``rate=max``, exactly as a recording from a port)
and analysed like a recording (:func:`labrig.analysis.pipeline.analyse_session`). Beside each session the
rig model is run directly (:func:`labrig.analysis.model.response.identified_cycle`, the rig as identified,
docs/model.md §D9). Every number the thesis gives in its text (:data:`THESIS_FIGURES`) is then set side by
side with the model's and the session's value, with the ratio and a verdict (:func:`verdict`: within ±30 %
or not; a point that a session cannot measure, or the thesis gives only as a bound, says so and why).
Also: the M_A sign rule against the detected impact-angle clusters, and the spring remedy (peaks with and
without the thesis' optimum spring; the simulated devices have no spring, so that part is the model's).

``--quick`` (:data:`QUICK_CONDITIONS`): the rigid steel-5mm and the flexible steel-1.5mm at all three speeds,
0 and 1.0 mm, 1 s sessions (the thesis' 4098 samples). The full campaign records 2 s sessions.

Runs go to a process pool on all local cores and are cached in ``DIR/cache`` (one JSON per condition, keyed
by the condition, duration, seed and a hash of labrig's source: any code change recomputes), the sessions
in ``DIR/sessions``. The report (HTML, JSON, CSV, markdown, PNG) is written by
:mod:`labrig.reproduce_report`.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import multiprocessing
import os
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from labrig import __version__
from labrig._json import to_jsonable
from labrig.errors import UsageError
from labrig.rig import CLEARANCES_MM, COUPLER_NAMES, IDENTIFIED_RIG, NOMINAL_SPEEDS_RPM, Conditions, check_number

#: the tolerance of a verdict: a value within ±30 % of the thesis' (issue 12)
TOLERANCE = 0.30
RIGID = "steel-5mm"
#: the flexible coupler of the quick set (the thinnest: the thesis' largest strains and its own 1 mm points)
QUICK_FLEXIBLE = "steel-1.5mm"
FULL_DURATION_S = 2.0
QUICK_DURATION_S = 1.0
SEED = 1

FULL_CONDITIONS: tuple[Conditions, ...] = tuple(
    Conditions(speed_rpm=s, clearance_mm=c, coupler=k)
    for k in COUPLER_NAMES for c in CLEARANCES_MM for s in NOMINAL_SPEEDS_RPM)
QUICK_CONDITIONS: tuple[Conditions, ...] = tuple(
    Conditions(speed_rpm=s, clearance_mm=c, coupler=k)
    for k in (RIGID, QUICK_FLEXIBLE) for c in (0.0, 1.0) for s in NOMINAL_SPEEDS_RPM)


# ----------------------------------------------------------------------------- the thesis' numbers
#: the quantities of the thesis' numbers: unit, and the key of the value in a run's model / session dict
UNITS = {"accel": "m/s²", "strain": "µε", "contact_force_x": "N", "contact_force_y": "N"}
VALUE_KEYS = {"accel": "peak_accel_m_s2", "strain": "peak_strain_microstrain",
              "contact_force_x": "peak_contact_force_x_N", "contact_force_y": "peak_contact_force_y_N"}


@dataclass(frozen=True)
class ThesisPoint:
    """One number the thesis gives in its text.

    quantity : ``"accel"`` (peak follower acceleration, m/s²), ``"strain"`` (peak mid-span strain, µε) or
    ``"contact_force_x"`` / ``"contact_force_y"`` (peak contact force at B, ground frame, N);
    bound : ``"approx"`` (the value, ±30 % passes) or ``"at_least"`` (the thesis gives a lower bound: passes
    from 0.7 x the value up); where : section and figure.
    """

    quantity: str
    coupler: str
    clearance_mm: float
    speed_rpm: float
    value: float
    where: str
    bound: str = "approx"

    @property
    def conditions(self) -> Conditions:
        return Conditions(speed_rpm=self.speed_rpm, clearance_mm=self.clearance_mm, coupler=self.coupler)

    @property
    def unit(self) -> str:
        return UNITS[self.quantity]


def _thesis_figures() -> tuple[ThesisPoint, ...]:
    from labrig.analysis.model.identify import THESIS_POINTS

    pts = [ThesisPoint(kind, c, cl, rpm, ref, where, "at_least" if "lower bound" in where else "approx")
           for kind, c, cl, rpm, ref, where in THESIS_POINTS]
    s1, _, s3 = NOMINAL_SPEEDS_RPM
    pts += [  # numbers in the text that the identification's list leaves out
        ThesisPoint("accel", "steel-1.5mm", 0.0, s1, 100.0, "§5.1.5 Fig. 57 ('100 m/s² for the joint with no clearance')"),
        ThesisPoint("strain", "aluminium-3mm", 0.0, s3, 400.0, "§4.1.1 Fig. 31 ('slightly higher than 400')"),
        ThesisPoint("strain", "steel-2mm", 0.0, s3, 1000.0, "§4.1.1 Fig. 32 ('reached 1000 µε')"),
        ThesisPoint("contact_force_x", "steel-5mm", 1.0, s3, 250.0, "§5.3.3 Fig. 70 (ADAMS, ground frame x)"),
        ThesisPoint("contact_force_y", "steel-5mm", 1.0, s3, 400.0, "§5.3.3 Fig. 70 (ADAMS, ground frame y)"),
    ]
    return tuple(pts)


#: every number of the thesis' text that a session of the campaign can be held against
THESIS_FIGURES: tuple[ThesisPoint, ...] = _thesis_figures()

_FORCE_MISS = ("the thesis' force is ADAMS' (a simulation whose contact stiffness and damping it does not give), "
               "not a measurement; the model's contact law was identified on the recorded accelerations, not on "
               "forces, and the recorded peak measures the impulse, not the force (docs/model.md §7.1)")
#: why a point the model misses is missed (docs/model.md §D9), by (quantity, coupler)
KNOWN_MISSES: dict[tuple[str, str], str] = {
    ("strain", "aluminium-4mm"): "strain depends on no contact parameter; a gauge off mid-span or a bridge gain "
                                 "(neither given) would explain it (docs/model.md §D9)",
    ("strain", "steel-1.5mm"): "> 2000 µε ('nearly plastic') is twice what a linear elastic bar loaded by the "
                               "mechanism's inertia gives; the axial load stays far below the Euler load (§D9)",
    ("strain", "steel-2mm"): "the thin steel bars stay below the measured strain: the impacts put the coupler in "
                             "tension, not buckling (§D9)",
    ("strain", "aluminium-3mm"): "strain depends on no contact parameter (§D9)",
    ("contact_force_x", "steel-5mm"): _FORCE_MISS,
    ("contact_force_y", "steel-5mm"): _FORCE_MISS,
}


def verdict(value: float | None, reference: float, bound: str = "approx", tolerance: float = TOLERANCE) -> str:
    """The verdict of one value against the thesis' number.

    Parameters
    ----------
    value : the model's or the session's value (same unit as ``reference``); None or NaN: not reached
    reference : the thesis' number
    bound : ``"approx"`` — passes within ±``tolerance`` (relative); ``"at_least"`` — the thesis gives a lower
        bound: passes from (1 - ``tolerance``) x ``reference`` up
    tolerance : relative tolerance (default 0.30)

    Returns
    -------
    ``"within"``, ``"outside"`` or ``"not reached"``

    Examples
    --------
    >>> verdict(130.0, 100.0), verdict(131.0, 100.0), verdict(69.0, 100.0), verdict(None, 100.0)
    ('within', 'outside', 'outside', 'not reached')
    >>> verdict(5000.0, 2000.0, "at_least"), verdict(1000.0, 2000.0, "at_least")
    ('within', 'outside')
    """
    if value is None or not math.isfinite(value):
        return "not reached"
    if bound not in ("approx", "at_least"):
        raise UsageError(f"bound must be 'approx' or 'at_least', got {bound!r}")
    r = value / reference
    ok = r >= 1.0 - tolerance if bound == "at_least" else (1.0 - tolerance) <= r <= (1.0 + tolerance)
    return "within" if ok else "outside"


# ----------------------------------------------------------------------------- one condition
def _mirror_deg(angles_rad: np.ndarray, direction: int) -> list[float]:
    a = np.mod(angles_rad if direction == 1 else 2 * math.pi - np.asarray(angles_rad), 2 * math.pi)
    return sorted(float(v) for v in np.degrees(a))


def ma_sign_changes_deg(coupler: str, speed_rpm: float, spring=None) -> list[float]:
    """Crank angles (deg, sorted) where M_A (the moment of R34 about A) changes sign for the identified rig
    (gravity, crank direction of labrig.rig.IDENTIFIED_RIG), ideal joints, constant speed, ``spring`` attached
    (default none): the thesis' impact rule (§3.4)."""
    from labrig.analysis.model.kinetostatics import predicted_impact_angles
    from labrig.analysis.model.mechanism import mirrored, rig_mechanism

    mech = rig_mechanism(coupler, identified=True)
    if spring is not None:
        from dataclasses import replace

        mech = replace(mech, spring=spring)
    d = int(IDENTIFIED_RIG["direction"])
    return _mirror_deg(predicted_impact_angles(mech if d == 1 else mirrored(mech), speed_rpm), d)


def model_values(c: Conditions, spring=None) -> dict:
    """The rig model's values at ``c`` computed directly (no device, no session): peak recorded acceleration
    (through the identified rig's causal chain at its bandwidth, as ``model=identified`` devices record it;
    the ideal joint unfiltered, as the identification scores it), peak
    |strain| (µε), peak |input torque| (N·m), impact angles (deg) and the M_A sign changes."""
    from labrig.analysis.model.response import DAQ_CHAIN_PHASE, daq_view, identified_cycle, in_rotation_sense

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cyc = identified_cycle(c.speed_rpm, c.clearance_mm, c.coupler, spring=spring)
    a = cyc.follower_accel_m_s2
    # recorded as `sim://rig?model=identified` (the session column's devices) records it: forward in time through
    # the causal chain (docs/model.md §D12)
    rec = daq_view(in_rotation_sense(cyc).follower_accel_m_s2, c.speed_rpm, bandwidth_hz=IDENTIFIED_RIG["bandwidth_hz"],
                   phase=DAQ_CHAIN_PHASE) if c.clearance_mm else a
    strain = np.concatenate([cyc.strain_top_microstrain, cyc.strain_bottom_microstrain])
    return {"peak_accel_m_s2": float(np.abs(rec).max()),
            "peak_strain_microstrain": float(np.abs(strain).max()) if np.any(strain) else float("nan"),
            "peak_torque_Nm": float(np.abs(cyc.input_torque_Nm).max()),
            "peak_contact_force_x_N": float(np.abs(cyc.contact_force_N[:, 0]).max()),
            "peak_contact_force_y_N": float(np.abs(cyc.contact_force_N[:, 1]).max()),
            **_impacts_by_angle(cyc.impact_angles_rad, cyc.impact_peak_force_N),
            "transient_angles_deg": _by_angle(cyc.transient_angles_rad)[0],
            "impacts_per_revolution": int(cyc.impact_angles_rad.size),
            "ma_sign_changes_deg": ma_sign_changes_deg(c.coupler, c.speed_rpm, spring)}


def _by_angle(angles_rad: np.ndarray) -> tuple[list[float], np.ndarray]:
    """Crank angles (rad) as degrees in [0, 360), in increasing order, and that order (indices)."""
    deg = np.degrees(np.mod(np.asarray(angles_rad, dtype=float), 2 * math.pi))
    order = np.argsort(deg, kind="stable")
    return [float(v) for v in deg[order]], order


def _impacts_by_angle(angles_rad: np.ndarray, peak_force_N: np.ndarray) -> dict:
    """The model's impacts in order of crank angle: ``impact_angles_deg`` in [0, 360) and each one's peak contact
    force ``impact_peak_force_N``."""
    deg, order = _by_angle(angles_rad)
    return {"impact_angles_deg": deg,
            "impact_peak_force_N": [float(v) for v in np.asarray(peak_force_N, dtype=float)[order]]}


def session_name(c: Conditions) -> str:
    """File stem of a condition's session, e.g. ``steel-5mm_1mm_277rpm``."""
    return f"{c.coupler}_{c.clearance_mm:g}mm_{c.speed_rpm:g}rpm"


def sim_url(c: Conditions, seed: int = SEED) -> str:
    """The ``sim://`` URL that records ``c`` as fast as the host can read (``rate=max``), the device playing the
    identified rig (``model=identified``: the model column's rig, through the same causal chain)."""
    from labrig.drivers.simulator import SimConfig

    return SimConfig(conditions=c, seed=seed, rate="max", model="identified").to_url()


def run_condition(c: Conditions, duration_s: float, session_dir: str | Path, seed: int = SEED) -> dict:
    """Record ``c`` from the simulated rig into ``session_dir``, analyse the session like a recording, and run
    the model directly. Returns a JSON-able dict: ``conditions``, ``session`` (the analysed values),
    ``model`` (:func:`model_values`), ``path``."""
    from labrig.acquisition import acquire
    from labrig.analysis.pipeline import analyse_session

    model = model_values(c)  # first: builds (compiles, on a cold cache) the contact model the device also runs
    path = Path(session_dir) / f"{session_name(c)}.h5"
    for stale in (path, Path(f"{path}.journal"), Path(f"{path}.lock")):
        stale.unlink(missing_ok=True)
    from labrig.drivers.simulator import SimConfig

    url = sim_url(c, seed)
    acquire(url, duration_s=duration_s, output=path, handle_signals=False, watchdog_s=30.0)
    a = analyse_session(path)
    s, st, tq = a.impact_summary, a.strain, a.torque
    tens = st.get("peak_tension_microstrain", math.nan) if st.get("source") else math.nan
    comp = st.get("peak_compression_microstrain", math.nan) if st.get("source") else math.nan
    # a typical revolution's peak (median over the revolutions), as the model's one steady revolution gives it
    # and the thesis reads it off its figures; the largest over the session grows with the impacts' spread
    session = {"peak_accel_m_s2": s.get("per_revolution_max_abs_accel_m_s2", {}).get("median", math.nan),
               "largest_peak_accel_m_s2": s.get("peak_accel_m_s2", math.nan),
               "peak_strain_microstrain": float(np.nanmax(np.abs([tens, comp]))) if np.isfinite([tens, comp]).any()
               else math.nan,
               "peak_torque_Nm": tq.get("peak_Nm", math.nan) if tq.get("source") else math.nan,
               "impacts_per_revolution": s.get("impacts_per_revolution", math.nan),
               "cluster_angles_deg": [float(v) for v in s.get("cluster_angles_deg", [])],
               "clusters": [{k: float(cl[k]) for k in ("angle_deg", "per_revolution", "size_median_m_s2",
                                                       "peak_mean_m_s2")} for cl in s.get("clusters", [])],
               "impact_rule_deg": [float(v) for v in a.predictions.get("impact_rule_deg", [])],
               "n_revolutions": a.crank.get("n_revolutions", 0),
               "precision": a.score["precision"] if a.score else math.nan,
               "recall": a.score["recall"] if a.score else math.nan,
               "device_model": SimConfig.from_url(url).model}  # the model the simulated devices played
    return to_jsonable({"conditions": {"speed_rpm": c.speed_rpm, "clearance_mm": c.clearance_mm, "coupler": c.coupler},
                        "duration_s": duration_s, "seed": seed, "path": str(path), "session": session,
                        "model": model})


def spring_remedy(speeds: Iterable[float] = NOMINAL_SPEEDS_RPM, clearance_mm: float = 1.0) -> list[dict]:
    """The thesis' spring remedy on the rigid coupler (§3.6): per speed, the model's recorded peak, visible
    impacts per revolution, peak torque and M_A sign changes with no spring, the mid-links spring and the
    thesis' optimum (b3 = 0.362, b4 = 0.031 m, k = 279 N/m, s0 = 0.110 m)."""
    from labrig.analysis.model.mechanism import THESIS_OPTIMUM_SPRING, mid_link_spring, rig_mechanism

    springs = {"none": None, "mid-links": mid_link_spring(rig_mechanism(RIGID, identified=True)),
               "optimum": THESIS_OPTIMUM_SPRING}
    rows = []
    for s in speeds:
        c = Conditions(speed_rpm=s, clearance_mm=clearance_mm, coupler=RIGID)
        for name, sp in springs.items():
            m = model_values(c, sp)
            rows.append({"speed_rpm": float(s), "clearance_mm": clearance_mm, "spring": name,
                         "peak_accel_m_s2": m["peak_accel_m_s2"], "impacts_per_revolution": m["impacts_per_revolution"],
                         "peak_torque_Nm": m["peak_torque_Nm"],
                         "ideal_joint_ma_sign_changes": len(m["ma_sign_changes_deg"]),
                         "ma_sign_changes_deg": m["ma_sign_changes_deg"]})
    return rows


# ----------------------------------------------------------------------------- cache
@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """labrig's version and a hash of its installed source (every .py of labrig, drivers, analysis)."""
    import labrig.analysis
    import labrig.drivers

    h = hashlib.sha1(__version__.encode())
    for pkg in (labrig.analysis, labrig.drivers, __import__("labrig")):
        root = Path(pkg.__file__).parent
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


def cache_key(kind: str, description: Any) -> str:
    """Key of one cached run: what it is, its description and :func:`code_version`."""
    text = json.dumps([kind, to_jsonable(description), code_version()], sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:20]


class Cache:
    """One JSON file per run in ``directory`` (written atomically)."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.hits = 0

    def get(self, key: str) -> dict | None:
        f = self.dir / f"{key}.json"
        if not f.exists():
            return None
        try:
            value = json.loads(f.read_text())
        except (OSError, ValueError):
            return None  # a damaged entry is recomputed
        self.hits += 1
        return value

    def put(self, key: str, value: dict) -> None:
        tmp = self.dir / f".{key}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(value))
        tmp.replace(self.dir / f"{key}.json")


# ----------------------------------------------------------------------------- the campaign
@dataclass
class Reproduction:
    """What :func:`reproduce` found: the runs, every thesis point, the M_A rule rows and the spring remedy."""

    output_dir: Path
    quick: bool
    duration_s: float
    runs: list[dict]
    points: list[dict]
    ma_rule: list[dict]
    spring: list[dict]
    code_version: str
    computed: int = 0
    cached: int = 0
    tolerance: float = TOLERANCE
    files: dict[str, Path] = field(default_factory=dict)

    def summary(self) -> dict:
        """Counts of verdicts, for the model and the sessions."""
        out = {}
        for who in ("model", "session"):
            v = [p[f"{who}_verdict"] for p in self.points]
            out[who] = {k: v.count(k) for k in ("within", "outside", "not reached")}
        return out


def thesis_points(runs: Sequence[dict]) -> list[dict]:
    """Every :data:`THESIS_FIGURES` point whose condition is among ``runs``: thesis, model and session values,
    their ratios to the thesis, verdicts, and why a point is missed or not reached."""
    by = {(r["conditions"]["coupler"], r["conditions"]["clearance_mm"], r["conditions"]["speed_rpm"]): r for r in runs}
    rows = []
    for p in THESIS_FIGURES:
        r = by.get((p.coupler, p.clearance_mm, p.speed_rpm))
        if r is None:
            continue
        row = {"quantity": p.quantity, "unit": p.unit, "coupler": p.coupler, "clearance_mm": p.clearance_mm,
               "speed_rpm": p.speed_rpm, "thesis": p.value, "bound": p.bound, "where": p.where}
        for who in ("model", "session"):
            v = r[who].get(VALUE_KEYS[p.quantity])
            v = math.nan if v is None else float(v)
            row[who] = v
            row[f"{who}_ratio"] = v / p.value if math.isfinite(v) else math.nan
            row[f"{who}_verdict"] = verdict(v, p.value, p.bound)
        why = []
        if row["model_verdict"] != "within":
            why.append("model: " + KNOWN_MISSES.get((p.quantity, p.coupler), "outside with the identified rig "
                                                                               "(docs/model.md §D9)"))
        if row["session_verdict"] == "not reached":
            why.append("session: a recording has no force channel (the thesis' number is ADAMS', a simulation)"
                       if p.quantity.startswith("contact_force") else
                       "session: the analysis found no value (no such channel or no complete revolution)")
        elif row["session_verdict"] != "within" and row["model_verdict"] == "within":
            why.append("session: the simulated devices' signal differs from the identified rig's here (their "
                       "model in drivers/simulator.py, noise, or the analysis; see the runs table)")
        row["why"] = "; ".join(why)
        rows.append(row)
    order = {c: i for i, c in enumerate(COUPLER_NAMES)}
    kinds = list(UNITS)
    return sorted(rows, key=lambda r: (kinds.index(r["quantity"]), order[r["coupler"]], r["clearance_mm"],
                                       r["speed_rpm"]))


def _circ(a: float, b: float) -> float:
    return float((a - b + 180.0) % 360.0 - 180.0)


def ma_rule_rows(runs: Sequence[dict]) -> list[dict]:
    """The M_A sign rule against the impact angles, per condition with clearance: the rule's angles (the
    identified rig's and the one the session analysis uses), the model's impacts and the session's detected
    clusters, with the offset of each detected cluster from the nearest sign change. Every angle but
    ``session_rule_deg`` (the session analysis' own rule, on the record's angle, JSON only) is the thesis'
    counter-clockwise theta: a session's clusters are converted from the angle its device's model plays on
    (``SimConfig.thesis_angle_deg``: psi = 360° - theta for the clockwise identified rig)."""
    from labrig.drivers.simulator import SimConfig

    rows = []
    for r in runs:
        c = r["conditions"]
        if not c["clearance_mm"]:
            continue
        device = SimConfig(model=r["session"].get("device_model", SimConfig().model))
        det = [device.thesis_angle_deg(d) for d in r["session"]["cluster_angles_deg"]]
        clusters = [{**cl, "angle_deg": device.thesis_angle_deg(cl["angle_deg"])} for cl in r["session"].get("clusters", [])]
        rule = r["model"]["ma_sign_changes_deg"]
        rows.append({"coupler": c["coupler"], "clearance_mm": c["clearance_mm"], "speed_rpm": c["speed_rpm"],
                     "ma_sign_changes_deg": rule, "session_rule_deg": r["session"]["impact_rule_deg"],
                     "model_impacts_deg": r["model"]["impact_angles_deg"], "detected_clusters_deg": det,
                     "detected_offsets_deg": [min((_circ(d, a) for a in rule), key=abs) if rule else math.nan
                                              for d in det],
                     "model_impact_peak_force_N": r["model"].get("impact_peak_force_N", []),
                     "model_transients_deg": r["model"].get("transient_angles_deg", []),
                     "detected_clusters": clusters,
                     "thesis": "two impacts per revolution, at the two sign changes of M_A (§3.4, Fig. 9)",
                     "two_impacts": two_impacts_verdict(len(rule), len(r["model"]["impact_angles_deg"]),
                                                        [cl["per_revolution"] for cl in clusters],
                                                        r["session"].get("device_model", "?"))})
    return rows


def two_impacts_verdict(sign_changes: int, model_impacts: int, cluster_rates: Sequence[float],
                        device_model: str = "pre-identification") -> str:
    """The thesis' statement (two impacts per revolution, at M_A's two sign changes) against one condition: the
    identified rig's (sign changes and impacts), and the session's clusters apart, since its simulated device
    plays ``device_model``. A cluster counts as an impact of every revolution when it occurs in at least half.

    >>> two_impacts_verdict(2, 2, [1.0, 0.9], "identified")
    'identified rig agrees: 2 sign changes of M_A, 2 impacts; session (identified device): 2 clusters in most revolutions'
    >>> two_impacts_verdict(4, 1, [1.0, 0.2])
    'identified rig differs: 4 sign changes of M_A, 1 impact; session (pre-identification device): 1 cluster in most revolutions (1 more, rarer)'
    """
    steady = sum(1 for x in cluster_rates if x >= 0.5)
    rarer = len(cluster_rates) - steady
    ok = sign_changes == 2 and model_impacts == 2
    text = (f"identified rig {'agrees' if ok else 'differs'}: {sign_changes} sign changes of M_A, {model_impacts} "
            f"impact{'' if model_impacts == 1 else 's'}; session ({device_model} device): {steady} "
            f"cluster{'' if steady == 1 else 's'} in most revolutions")
    return text + (f" ({rarer} more, rarer)" if rarer else "")


def check_output_dir(output_dir: str | Path, force: bool = False) -> Path:
    """``output_dir`` may take a report: a folder (made if missing) in a writable place; a report already in it
    is refused without ``force``. UsageError (exit 2, one line) before any work."""
    from labrig.cli_options import new_output
    from labrig.reproduce_report import REPORT_FILES

    d = Path(output_dir)
    if d.exists() and not d.is_dir():
        raise UsageError(f"--output {d} is a file; give a folder for the report")
    if not force and d.is_dir() and any((d / f).exists() for f in REPORT_FILES):
        raise UsageError(f"--output {d} already holds a report; choose a new folder or pass --force to overwrite it")
    new_output(d / REPORT_FILES[0], force=force, option="--output")  # a file under it, a read-only place
    return d


def _progress_bar(total: int, enabled: bool):
    """A rich progress bar on stderr (a do-nothing one when disabled)."""
    if not enabled:
        return None
    try:  # rich comes with typer
        from rich.console import Console
    except ImportError:  # pragma: no cover
        return None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   console=Console(stderr=True), transient=False)
    bar.start()
    bar.add_task("labrig reproduce", total=total)
    return bar


def reproduce(output_dir: str | Path = "labrig-reproduce", *, quick: bool = False, force: bool = False,
              conditions: Sequence[Conditions] | None = None, duration_s: float | None = None,
              workers: int | None = None, progress: bool = False,
              echo: Callable[[str], None] | None = None) -> Reproduction:
    """Reproduce the thesis' campaign and write the report into ``output_dir``.

    Parameters
    ----------
    output_dir : folder of the report (``report.html``, ``report.json``, ``thesis_points.csv``,
        ``model-vs-thesis.md``, PNG figures), the sessions (``sessions/``) and the run cache (``cache/``)
    quick : the documented subset (:data:`QUICK_CONDITIONS`, 1 s sessions) instead of :data:`FULL_CONDITIONS`
        (2 s sessions)
    force : overwrite a report already in ``output_dir`` (cached runs are reused: their key holds the code
        version, so they are never stale)
    conditions, duration_s : another set of conditions / session length (s) (tests, notebooks)
    workers : processes (default: all local cores; 1 runs in this process)
    progress : a progress bar on stderr
    echo : one line per finished condition (None: silent)

    Returns
    -------
    Reproduction (its ``files`` are the report's files)
    """
    from labrig.reproduce_report import write_reproduction

    n_workers = int(check_number(workers, "--workers", 1, 1024, integer=True) if workers is not None
                    else os.cpu_count() or 1)
    out = check_output_dir(output_dir, force)
    conds = list(conditions if conditions is not None else (QUICK_CONDITIONS if quick else FULL_CONDITIONS))
    if not conds:
        raise UsageError("no conditions to reproduce")
    duration = float(duration_s if duration_s is not None else (QUICK_DURATION_S if quick else FULL_DURATION_S))
    sessions = out / "sessions"
    sessions.mkdir(parents=True, exist_ok=True)
    cache = Cache(out / "cache")
    keys = [cache_key("condition", [c.speed_rpm, c.clearance_mm, c.coupler, duration, SEED]) for c in conds]
    results: dict[int, dict] = {}
    todo = []
    for i, k in enumerate(keys):
        hit = cache.get(k)
        if hit is not None and Path(hit["path"]).exists():
            results[i] = hit
        else:
            todo.append(i)
    speeds = sorted({c.speed_rpm for c in conds if c.coupler == RIGID} or {conds[0].speed_rpm})
    spring_key = cache_key("spring", speeds)
    spring = cache.get(spring_key)
    spring_new = spring is None
    bar = _progress_bar(len(todo) + (spring is None), progress)

    def done(i: int, value: dict) -> None:
        cache.put(keys[i], value)
        results[i] = value
        if bar is not None:
            bar.advance(0)
        if echo is not None:
            echo(f"  {session_name(conds[i])}: recorded and analysed")

    try:
        if n_workers > 1 and len(todo) > 1:
            # spawned workers: nothing of this process (the progress bar's thread, numba's state) is forked
            with ProcessPoolExecutor(max_workers=min(n_workers, len(todo) + 1),
                                     mp_context=multiprocessing.get_context("spawn")) as pool:
                futs = {pool.submit(run_condition, conds[i], duration, sessions): i for i in todo}
                spring_fut = pool.submit(spring_remedy, speeds) if spring is None else None
                for f in as_completed(futs):
                    done(futs[f], f.result())
                if spring_fut is not None:
                    spring = {"rows": spring_fut.result()}
        else:
            for i in todo:
                done(i, run_condition(conds[i], duration, sessions))
            if spring is None:
                spring = {"rows": spring_remedy(speeds)}
        if spring_new:
            cache.put(spring_key, spring)
            if bar is not None:
                bar.advance(0)
    finally:
        if bar is not None:
            bar.stop()
    runs = [results[i] for i in range(len(conds))]
    rep = Reproduction(out, bool(quick), duration, runs, thesis_points(runs), ma_rule_rows(runs), spring["rows"],
                       code_version(), computed=len(todo), cached=len(keys) - len(todo))
    rep.files = write_reproduction(rep)
    return rep


__all__ = ["reproduce", "Reproduction", "ThesisPoint", "THESIS_FIGURES", "FULL_CONDITIONS", "QUICK_CONDITIONS",
           "verdict", "model_values", "run_condition", "spring_remedy", "thesis_points", "ma_rule_rows",
           "ma_sign_changes_deg", "check_output_dir", "code_version", "cache_key", "Cache", "TOLERANCE"]
