"""The session's test conditions and what the mechanism model predicts under them.

The recorded conditions (checked by :class:`labrig.rig.Conditions`), the conditions the model curves use (the
measured crank speed), the ideal-joint acceleration curve (an optional detector baseline), the impact-rule and
clearance-model impact angles, and the session's impact truth. The model is imported inside the functions:
the clearance model loads numba (+100 MB peak RSS), which an analysis without the comparison does not need.
When numba is not loaded yet, the clearance model runs in a short-lived forked child (:func:`_isolated`) before
the chunked pass, so its ~105 MB (numba, llvmlite, the compiled kernel) never stack on the pass's memory and
never stay in the analysing process.
"""
from __future__ import annotations

import multiprocessing
import sys
import threading

import numpy as np

from labrig.analysis.pipeline.params import PipelineParams
from labrig.analysis.signals.cycles import TWO_PI
from labrig.errors import ConfigError, LabrigError, SessionFormatError
from labrig.rig import ACCEL_SENSOR_DISTANCE_M, MAX_SPEED_RPM, RIGID_COUPLER, Conditions

#: the recorded nominal crank speed and the measured one may differ by this fraction before the analysis warns
SPEED_MISMATCH_FRACTION = 0.02


def _conditions_for_analysis(reader, path, pulses: np.ndarray, fs: float) -> tuple[Conditions, dict, dict]:
    """(recorded conditions, conditions for the model curves, {"source", "notes", "warnings"}).

    The model curves use the crank speed measured from the index pulses, not the recorded nominal one
    (which may be unknown, or wrong); a recorded speed more than :data:`SPEED_MISMATCH_FRACTION` away from the
    measured one is a warning. Recorded values that the rig cannot have are a SessionFormatError (exit 2).
    """
    try:
        recorded = Conditions.from_record(dict(reader.conditions or {}), where=f"{path}: recorded conditions")
    except ConfigError as exc:
        raise SessionFormatError(f"{exc}; correct them with `labrig annotate {path}`") from None
    measured = float(60.0 * fs * (pulses.size - 1) / (pulses[-1] - pulses[0]))
    notes: list[str] = []
    warnings: list[str] = []
    nominal = recorded.speed_rpm
    if nominal is None:
        warnings.append(f"{path}: no recorded crank speed; the analysis uses the measured {measured:.1f} rpm "
                        f"(index pulses); record it with `labrig annotate {path} --speed RPM`")
    elif abs(nominal - measured) > SPEED_MISMATCH_FRACTION * measured:
        warnings.append(f"{path}: recorded nominal speed {nominal:g} rpm differs from the measured {measured:.1f} rpm "
                        f"by {abs(nominal - measured) / measured:.0%}; the analysis uses the measured speed "
                        f"(correct the session with `labrig annotate {path} --speed RPM`)")
    notes.append(f"model curves at the measured crank speed {measured:.1f} rpm (index pulses)"
                 + ("" if nominal is None else f"; recorded nominal {nominal:g} rpm"))
    model = recorded.as_dict()
    model["speed_rpm"] = measured if 0 < measured <= MAX_SPEED_RPM else None
    # the clearance model is expensive and cached by speed: the nominal speed when it agrees with the measured
    model["model_speed_rpm"] = nominal if nominal is not None and not warnings else (
        None if model["speed_rpm"] is None else float(round(measured)))
    if recorded.coupler is None:  # the kinematics (ideal-joint curve) do not depend on the coupler; the forces do
        model["coupler_for_kinematics"] = RIGID_COUPLER
    return recorded, model, {"source": "index pulses", "notes": notes, "warnings": warnings}


#: accelerometer position: distance from B toward C on the follower (m)
SENSOR_DISTANCE_M = ACCEL_SENSOR_DISTANCE_M


def _ideal_joint_curve(conditions: dict, n_grid: int = 3600) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(crank grid, ideal-joint sensor-axis acceleration, its peak |a|) for the conditions, or None.

    The rigid-body acceleration of the follower point ``SENSOR_DISTANCE_M`` from B along the sensor axis n4,
    alpha4 (L4 - d) at constant crank speed — the same curve as ``steady_state_cycle(speed, 0, coupler)
    .follower_accel_m_s2`` (test_pipeline), computed from the kinematics alone (importing the clearance model
    would load numba: +100 MB peak RSS)."""
    speed, coupler = conditions.get("speed_rpm"), conditions.get("coupler") or conditions.get("coupler_for_kinematics")
    if speed is None or coupler is None:
        return None
    try:
        from labrig.analysis.model.kinematics import kinematics
        from labrig.analysis.model.mechanism import default_mechanism

        mech = default_mechanism(str(coupler))
        grid = np.arange(n_grid) * (TWO_PI / n_grid)
        a = kinematics(mech, grid, float(speed) * TWO_PI / 60.0).alpha4 * (mech.L4 - SENSOR_DISTANCE_M)
    except (LabrigError, ValueError, KeyError, TypeError):
        return None
    a = np.asarray(a, dtype=float)
    return grid, a, float(np.abs(a).max())


#: the truth's events that are neither required nor false (docs/model.md §D12, §D13), by array prefix
NEUTRAL_TRUTH = ("transient", "subvisible")


def truth_neutral(truth: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """(start times, spans; s) of a simulated session's neutral events: its visible transients without a contact
    (``transient_*``) and its events below the visibility rule that the record still shows (``subvisible_*``);
    ``None`` when the truth lists neither (an older session). A detection on one is neither found nor false.

    >>> truth_neutral({"transient_t_s": [1.0], "transient_span_s": [0.01], "subvisible_t_s": [0.5],
    ...                "subvisible_span_s": [0.02]})
    (array([1. , 0.5]), array([0.01, 0.02]))
    """
    kinds = [k for k in NEUTRAL_TRUTH if f"{k}_t_s" in truth]
    if not kinds:
        return None
    return tuple(np.concatenate([np.asarray(truth[f"{k}_{c}"], dtype=float).ravel() for k in kinds])
                 for c in ("t_s", "span_s"))


def _impact_truth(reader) -> dict | None:
    """The impact arrays of the session's truth, without loading the per-sample truth arrays (tens of MB)
    when the reader is a labrig SessionReader (h5py file at ``_file``); other readers: ``reader.truth``."""
    f = getattr(reader, "_file", None)
    try:
        if f is not None and "truth" in f:
            grp = f["truth"]
            keys = ("impact_t_s", "impact_crank_angle_deg") + tuple(f"{n}_{c}" for n in NEUTRAL_TRUTH
                                                                      for c in ("t_s", "span_s"))
            return {k: grp[k][()] for k in keys if k in grp}
    except (TypeError, KeyError, AttributeError):
        pass
    return getattr(reader, "truth", None)


def clearance_model(conditions: dict) -> tuple[list[float], dict] | str | None:
    """(impact angles (deg, sorted), parameters) of the clearance model the simulated devices run
    (``device_cycle``, the detector is tuned to it) at the conditions' model speed; the reason as a string if
    the model cannot run there; None without speed, clearance or coupler. Computed in a forked child when
    numba is not loaded yet (:func:`_isolated`); cached per (speed, clearance, coupler)."""
    speed, clearance, coupler = conditions.get("speed_rpm"), conditions.get("clearance_mm"), conditions.get("coupler")
    if speed is None or clearance is None or coupler is None:
        return None
    key = (float(conditions.get("model_speed_rpm") or speed), float(clearance), str(coupler))
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = _isolated(_clearance_model, *key)
    return _MODEL_CACHE[key]


_MODEL_CACHE: dict = {}


def _clearance_model(speed_rpm: float, clearance_mm: float, coupler: str) -> tuple[list[float], dict] | str:
    try:
        from labrig.analysis.model.response import device_cycle

        cyc = device_cycle(speed_rpm, clearance_mm, coupler)
    except (LabrigError, ValueError) as exc:
        return f"clearance model unavailable: {exc}"
    angles = sorted(float(v) for v in np.degrees(np.mod(cyc.impact_angles_rad, TWO_PI)))
    params = {k: v for k, v in cyc.params.items() if isinstance(v, (int, float, str)) and k in (
        "model", "contact_model", "restitution", "friction", "radial_clearance_m",
        "contact_stiffness_N_per_m_pow_n", "n_modes", "sensor_distance_m")}
    return angles, params


def _isolated(fn, *args, fork: bool | None = None):
    """``fn(*args)``, in a forked child process when ``fork`` (default: when the platform forks, numba is not
    loaded in this process yet and no other thread runs, so forking is safe); the result comes back pickled.

    The child shares this process's pages copy-on-write; what it loads itself (numba, llvmlite, the clearance
    kernel: ~105 MB) is returned to the system when it exits. An exception in the child is raised here; a
    child that dies without an answer falls back to calling ``fn`` in this process."""
    if fork is None:  # a daemonic process (a ProcessPoolExecutor's worker) may not have children
        fork = "numba" not in sys.modules and threading.active_count() == 1 \
            and "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon
    if not fork:
        return fn(*args)
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, fn, args), daemon=True)
    try:
        proc.start()
    except (OSError, AssertionError):  # no process to spare (EAGAIN, ENOMEM) or not allowed: compute here
        recv.close()
        send.close()
        return fn(*args)
    send.close()
    try:
        status, value = recv.recv()
    except EOFError:
        status, value = "died", None
    finally:
        recv.close()
        proc.join()
    if status == "ok":
        return value
    if status == "raised":
        raise value
    return fn(*args)


def _child(send, fn, args) -> None:
    try:
        answer = ("ok", fn(*args))
    except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
        answer = ("raised", exc)
    try:
        send.send(answer)
    except Exception as exc:  # noqa: BLE001 - an unpicklable answer: say what it was
        send.send(("raised", RuntimeError(f"{type(exc).__name__}: {exc} (sending {answer[0]!r} from the child)")))
    finally:
        send.close()


def _predictions(conditions: dict, summary: dict, p: PipelineParams,
                 model: tuple[list[float], dict] | str | None = None) -> dict:
    """Impact-rule and clearance-model impact angles for the session's conditions, and the comparison.

    ``model``: the result of :func:`clearance_model` if computed already (else computed here)."""
    out: dict = {"impact_rule_deg": [], "model_deg": None, "notes": []}
    speed, clearance, coupler = conditions.get("speed_rpm"), conditions.get("clearance_mm"), conditions.get("coupler")
    if speed is None or coupler is None:
        out["notes"].append("session has no speed/coupler conditions: no predictions")
        return out
    try:
        from labrig.analysis.model.kinetostatics import predicted_impact_angles
        from labrig.analysis.model.mechanism import default_mechanism

        mech = default_mechanism(str(coupler))
        out["impact_rule_deg"] = [float(v) for v in np.degrees(predicted_impact_angles(mech, float(speed)))]
    except LabrigError as exc:
        out["notes"].append(f"impact rule unavailable: {exc}")
    if p.model_comparison and clearance is not None:
        got = model if model is not None else clearance_model(conditions)
        if isinstance(got, str):
            out["notes"].append(got)
        elif got is not None:
            out["model_deg"], out["model_params"] = got
    detected = np.asarray(summary.get("cluster_angles_deg", []), dtype=float)
    clusters = summary.get("clusters", [])
    for key, name in (("impact_rule_deg", "vs_impact_rule"), ("model_deg", "vs_model")):
        pred = out.get(key)
        if not pred or detected.size == 0:
            out[name] = []
            continue
        # nearest detected cluster to each prediction (angles wrap)
        rows = []
        for a in pred:  # loop over predicted angles (a handful)
            d = np.array([_circ_diff(c, a) for c in detected])
            k = int(np.argmin(np.abs(d)))
            rows.append({"predicted_deg": a, "detected_deg": float(detected[k]), "offset_deg": float(d[k]),
                         "per_revolution": clusters[k]["per_revolution"] if k < len(clusters) else None})
        out[name] = rows
    return out


def _circ_diff(a_deg: float, b_deg: float) -> float:
    return float((a_deg - b_deg + 180.0) % 360.0 - 180.0)
