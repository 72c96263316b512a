"""Measured vs predicted over one crank revolution (aligned by the index pulse: crank angle 0 at the pulse).

Panels (whatever the session has):

1. follower acceleration: measured cycle mean ± std and a few single revolutions, against the ideal-joint
   model (rigid kinematics, ``steady_state_cycle(speed, 0, coupler)``) and the clearance model's cycle
   (``steady_state_cycle(speed, clearance, coupler)``); the impact rule's angles (sign changes of M_A) and the
   model's impact angles as vertical lines, detected impacts as markers;
2. coupler strain against the flexible-coupler model (``strain_top_microstrain``);
3. crank torque (from the motor current) against the kinetostatic torque ``T2`` (ideal joint) and the
   clearance model's input torque.

The figure states the model parameters it used in a text box. Saved by extension (png/svg/pdf), Agg canvas.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from labrig.analysis.plots import new_figure, outside_legend, save_figure
from labrig.errors import AnalysisError, LabrigError
from labrig.rig import ACCEL_SENSOR_DISTANCE_M, rpm_to_rad_s


def model_curves(speed_rpm: float, clearance_mm: float, coupler: str) -> dict:
    """Model curves over crank angle (deg) for the overlay; missing pieces are left out (reason in ``notes``)."""
    from labrig.analysis.model.kinetostatics import kinetostatics, predicted_impact_angles
    from labrig.analysis.model.mechanism import default_mechanism
    from labrig.analysis.model.response import steady_state_cycle

    out: dict = {"notes": []}
    mech = default_mechanism(coupler)
    w = rpm_to_rad_s(speed_rpm)
    grid = np.arange(720) * (2 * np.pi / 720)
    out["kin_angle_deg"] = np.degrees(grid)
    out["kinetostatic_torque_Nm"] = kinetostatics(mech, grid, w).T2
    out["impact_rule_deg"] = np.degrees(predicted_impact_angles(mech, speed_rpm))
    ideal = steady_state_cycle(speed_rpm, 0.0, coupler)
    out["ideal_angle_deg"] = np.degrees(ideal.crank_angle_rad)
    out["ideal_accel_m_s2"] = ideal.follower_accel_m_s2
    # a rigid coupler (no bending modes in the model) has no bending strain to compare: no flat zero curve
    # labelled "flexible coupler", a note instead
    bending = bool(np.any(ideal.strain_top_microstrain))
    if bending:
        out["ideal_strain_microstrain"] = ideal.strain_top_microstrain
    else:
        out["notes"].append(f"{coupler} is rigid in the model (no bending modes): no model bending strain to overlay")
    params = {"L1..L4 (m)": f"{mech.L1:g}, {mech.L2:g}, {mech.L3:g}, {mech.L4:g}",
              "m2, m3, m4 (kg)": f"{mech.m2:g}, {mech.m3:.3g}, {mech.m4:.3g}",
              "sensor from B (m)": f"{ideal.params.get('sensor_distance_m', ACCEL_SENSOR_DISTANCE_M):g}"}
    if clearance_mm > 0:
        try:
            cyc = steady_state_cycle(speed_rpm, clearance_mm, coupler)
            out["cl_angle_deg"] = np.degrees(cyc.crank_angle_rad)
            out["cl_accel_m_s2"] = cyc.follower_accel_m_s2
            if bending:
                out["cl_strain_microstrain"] = cyc.strain_top_microstrain
            out["cl_torque_Nm"] = cyc.input_torque_Nm
            out["model_impact_deg"] = np.degrees(np.mod(cyc.impact_angles_rad, 2 * np.pi))
            cp = cyc.params
            params["contact"] = f"{cp.get('contact_model')}, e={cp.get('restitution')}, mu={cp.get('friction')}"
            params["radial clearance (mm)"] = f"{cp.get('radial_clearance_m', 0) * 1e3:g}"
            if cp.get("coupler_modes_hz"):
                params["coupler modes (Hz)"] = ", ".join(f"{f:.0f}" for f in cp["coupler_modes_hz"])
        except (LabrigError, ValueError) as exc:
            out["notes"].append(f"clearance model unavailable: {exc}")
    elif ideal.params.get("coupler_modes_hz"):
        params["coupler modes (Hz)"] = ", ".join(f"{f:.0f}" for f in ideal.params["coupler_modes_hz"])
    out["params"] = params
    return out


#: the y axis spans the measured data and this fraction of its range beyond each end
Y_MARGIN = 0.15


def measured_limits(*measured: np.ndarray) -> tuple[float, float]:
    """Y-axis limits from the measured curves alone: their finite range widened by :data:`Y_MARGIN` each side.

    >>> measured_limits(np.array([-1.0, 1.0]))
    (-1.3, 1.3)
    """
    v = np.concatenate([np.ravel(np.asarray(m, dtype=float)) for m in measured])
    v = v[np.isfinite(v)]
    if not v.size:
        return (-1.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    pad = Y_MARGIN * (hi - lo) if hi > lo else max(abs(hi), 1.0) * Y_MARGIN
    return (round(lo - pad, 12), round(hi + pad, 12))


def clip_model(ax, limits: tuple[float, float], curves: list[tuple[np.ndarray, np.ndarray, str]], unit: str) -> list[str]:
    """Hold the axes at the measured ``limits``; model values beyond them are marked at the edge (triangles in the
    curve's colour) and named in a note. Returns the notes ("clearance model reaches -17.5 N·m, clipped")."""
    lo, hi = limits
    ax.set_ylim(lo, hi)
    notes = []
    for x, y, label in curves:
        y = np.asarray(y, dtype=float)
        out_hi, out_lo = y > hi, y < lo
        if not (out_hi.any() or out_lo.any()):
            continue
        color = next((ln.get_color() for ln in ax.get_lines() if ln.get_label() == label), "k")
        span = hi - lo
        if out_hi.any():
            ax.plot(np.asarray(x)[out_hi], np.full(int(out_hi.sum()), hi - 0.02 * span), "^", color=color, ms=4,
                    clip_on=False)
        if out_lo.any():
            ax.plot(np.asarray(x)[out_lo], np.full(int(out_lo.sum()), lo + 0.02 * span), "v", color=color, ms=4,
                    clip_on=False)
        ext = float(y[out_hi].max()) if out_hi.any() and (not out_lo.any() or y.max() - hi >= lo - y.min()) \
            else float(y[out_lo].min())
        notes.append(f"{label} reaches {ext:.3g} {unit}, clipped to the measured range (marked ▲▼)")
    if notes:
        ax.text(0.01, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize="x-small", va="bottom",
                bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
    return notes


def model_for(analysis) -> dict:
    """:func:`model_curves` at the session's conditions (a note instead when it has none or the model fails)."""
    c = analysis.conditions
    speed, clearance, coupler = c.get("speed_rpm"), c.get("clearance_mm"), c.get("coupler")
    if speed is None or coupler is None:
        return {"notes": ["session has no conditions: no model"], "params": {}}
    try:
        return model_curves(float(speed), float(clearance or 0.0), str(coupler))
    except LabrigError as exc:
        return {"notes": [f"model unavailable: {exc}"], "params": {}}


#: (panel, profile key, unit, [(model angle key, model value key, label)]) of the overlay
PANELS = (("accel", "accel", "m/s²", (("ideal_angle_deg", "ideal_accel_m_s2", "ideal joint (kinematics)"),
                                      ("cl_angle_deg", "cl_accel_m_s2", "clearance model"))),
          ("strain", "strain", "µε", (("ideal_angle_deg", "ideal_strain_microstrain", "flexible coupler, ideal joint"),
                                      ("cl_angle_deg", "cl_strain_microstrain", "flexible coupler, clearance model"))),
          ("torque", "torque", "N·m", (("kin_angle_deg", "kinetostatic_torque_Nm", "kinetostatic T2 (ideal joint)"),
                                       ("cl_angle_deg", "cl_torque_Nm", "clearance model input torque"))))


def measured_arrays(analysis, key: str) -> list[np.ndarray]:
    """The measured data a panel's y axis is chosen from: cycle mean ± std; for the acceleration also the single
    revolutions drawn and the detected impact peaks."""
    pr = analysis.profiles[key]
    out = [pr["mean"] - pr["std"], pr["mean"] + pr["std"]]
    if key == "accel":
        out += [analysis.revolutions_accel[:5], analysis.impacts.peak_m_s2[:400]]
    return out


def overlay_summary(analysis, model: dict | None = None) -> dict:
    """The overlay's numbers (JSON-able): per panel the measured cycle-mean range and each model curve's range,
    which model curves leave the measured range, the predicted and detected impact angles and the model's parameters."""
    model = model_for(analysis) if model is None else model
    panels = {}
    for name, key, unit, curves in PANELS:
        pr = analysis.profiles.get(key)
        if pr is None:
            continue
        lo, hi = measured_limits(*measured_arrays(analysis, key))
        mean = np.asarray(pr["mean"], dtype=float)
        models = {}
        for _, vkey, label in curves:
            if vkey in model:
                y = np.asarray(model[vkey], dtype=float)
                models[label] = {"min": float(np.nanmin(y)), "max": float(np.nanmax(y)),
                                 "outside_measured_axis": bool((y < lo).any() or (y > hi).any())}
        panels[name] = {"unit": unit, "n_revolutions": int(pr["n"]), "measured_mean_min": float(np.nanmin(mean)),
                        "measured_mean_max": float(np.nanmax(mean)), "axis": [lo, hi], "models": models}
    return {"path": analysis.path, "conditions": analysis.conditions, "panels": panels,
            "impact_rule_deg": [float(a) for a in model.get("impact_rule_deg", [])],
            "model_impact_deg": [float(a) for a in model.get("model_impact_deg", [])],
            "detected_cluster_deg": list(analysis.impact_summary.get("cluster_angles_deg", [])),
            "model_params": model.get("params", {}), "notes": list(model.get("notes", []))}


def plot_overlay(analysis, *, path: str | Path | None = None, dpi: int = 100, model: dict | None = None) -> Figure:
    """Overlay figure of a :class:`labrig.analysis.pipeline.SessionAnalysis` (see the module docstring)."""
    prof = analysis.profiles
    if "accel" not in prof:
        raise AnalysisError(f"{analysis.path}: no complete revolution to overlay; record at least two index pulses apart")
    c = analysis.conditions
    speed, clearance, coupler = c.get("speed_rpm"), c.get("clearance_mm"), c.get("coupler")
    model = model_for(analysis) if model is None else model
    panels = ["accel"] + [k for k in ("strain", "torque") if k in prof]
    fig = new_figure(11.0, 3.2 * len(panels) + 0.8)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    n_rev = prof["accel"]["n"]

    def measured(ax, key, label):
        pr = prof[key]
        ang = pr["angle_deg"]
        ax.fill_between(ang, pr["mean"] - pr["std"], pr["mean"] + pr["std"], color="tab:orange", alpha=0.3,
                        label="measured ± 1 std")
        ax.plot(ang, pr["mean"], color="tab:red", lw=1.0, label=f"measured mean ({pr['n']} rev)")
        ax.set_ylabel(label)

    ax = axes[0]
    if analysis.revolutions_accel.shape[0]:
        ang = prof["accel"]["angle_deg"]
        ax.plot(ang, analysis.revolutions_accel[:5].T, color="0.75", lw=0.4)
    measured(ax, "accel", "follower acceleration (m/s²)")
    if "ideal_accel_m_s2" in model:
        ax.plot(model["ideal_angle_deg"], model["ideal_accel_m_s2"], color="tab:blue", lw=1.2, label="ideal joint (kinematics)")
    if "cl_accel_m_s2" in model:
        ax.plot(model["cl_angle_deg"], model["cl_accel_m_s2"], color="tab:green", lw=0.8, alpha=0.8,
                label=f"clearance model ({clearance:g} mm)")
    for i, a in enumerate(model.get("impact_rule_deg", [])):
        ax.axvline(float(a) % 360, color="tab:blue", ls="--", lw=0.9, label="impact rule (M_A = 0)" if i == 0 else None)
    for i, a in enumerate(model.get("model_impact_deg", [])):
        ax.axvline(float(a) % 360, color="tab:green", ls=":", lw=1.2, label="model impacts" if i == 0 else None)
    imp = analysis.impacts
    if len(imp):
        sel = slice(0, min(len(imp), 400))
        ax.plot(imp.crank_angle_deg[sel], imp.peak_m_s2[sel], "v", color="tab:red", ms=3, alpha=0.6,
                label="detected impacts (peak |a|)")
    clip_model(ax, measured_limits(*measured_arrays(analysis, "accel")),
               [(model[f"{k}_angle_deg"], model[f"{k}_accel_m_s2"], lab) for k, lab in
                (("ideal", "ideal joint (kinematics)"), ("cl", f"clearance model ({clearance:g} mm)"))
                if f"{k}_accel_m_s2" in model], "m/s²")
    outside_legend(ax, labelspacing=0.3)
    k = 1
    if "strain" in prof:
        ax = axes[k]
        k += 1
        measured(ax, "strain", "coupler strain (µε)")
        if "ideal_strain_microstrain" in model:
            ax.plot(model["ideal_angle_deg"], model["ideal_strain_microstrain"], color="tab:blue", lw=1.0,
                    label="flexible coupler, ideal joint")
        if "cl_strain_microstrain" in model:
            ax.plot(model["cl_angle_deg"], model["cl_strain_microstrain"], color="tab:green", lw=0.8,
                    label="flexible coupler, clearance model")
        clip_model(ax, measured_limits(*measured_arrays(analysis, "strain")),
                   [(model[f"{k}_angle_deg"], model[f"{k}_strain_microstrain"], lab) for k, lab in
                    (("ideal", "flexible coupler, ideal joint"), ("cl", "flexible coupler, clearance model"))
                    if f"{k}_strain_microstrain" in model], "µε")
        outside_legend(ax)
    if "torque" in prof:
        ax = axes[k]
        measured(ax, "torque", "crank torque (N·m)")
        if "kinetostatic_torque_Nm" in model:
            ax.plot(model["kin_angle_deg"], model["kinetostatic_torque_Nm"], color="tab:blue", lw=1.0,
                    label="kinetostatic T2 (ideal joint)")
        if "cl_torque_Nm" in model:
            ax.plot(model["cl_angle_deg"], model["cl_torque_Nm"], color="tab:green", lw=0.6, alpha=0.7,
                    label="clearance model input torque")
        clip_model(ax, measured_limits(*measured_arrays(analysis, "torque")),
                   [(x, y, lab) for x, y, lab in
                    ((model.get("kin_angle_deg"), model.get("kinetostatic_torque_Nm"), "kinetostatic T2 (ideal joint)"),
                     (model.get("cl_angle_deg"), model.get("cl_torque_Nm"), "clearance model input torque"))
                    if y is not None], "N·m")
        outside_legend(ax)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.set_xlim(0, 360)
    axes[-1].set_xlabel("crank angle from the index pulse (deg)")
    fig.suptitle(f"{Path(analysis.path).name}: {speed} rpm, clearance {clearance} mm, {coupler} — measured vs model "
                 f"({n_rev} revolutions)", fontsize="medium")
    items = list(model.get("params", {}).items())
    text = "model: " + "; ".join(f"{k} {v}" for k, v in items[:3])
    if len(items) > 3:
        text += "\n       " + "; ".join(f"{k} {v}" for k, v in items[3:])
    if analysis.strain.get("source") == "bridge":
        b = analysis.strain["bridge"]
        text += f"\nstrain: {b['type']} bridge, GF {b['gauge_factor']:g}, gain {b['gain']:g}, Vex {b['excitation_V']:g} V, zero {b['zero_V']:.4f} V"
    if analysis.torque.get("constants"):
        t = analysis.torque["constants"]
        text += f"\ntorque = {t['pulley_ratio']:g} x {t['efficiency']:g} x {t['kt_Nm_per_A']:g} N·m/A x (I - {t['noload_current_A']:g} A)"
    for note in model.get("notes", []):
        text += f"\n{note}"
    axes[0].set_title(text, fontsize="x-small", loc="left")
    if path is not None:
        save_figure(fig, path, dpi=dpi)
    return fig


__all__ = ["plot_overlay", "model_curves", "model_for", "overlay_summary", "measured_limits", "clip_model"]
