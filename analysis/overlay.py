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

from labrig.analysis.plots import new_figure, save_figure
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
    out["ideal_strain_microstrain"] = ideal.strain_top_microstrain
    params = {"L1..L4 (m)": f"{mech.L1:g}, {mech.L2:g}, {mech.L3:g}, {mech.L4:g}",
              "m2, m3, m4 (kg)": f"{mech.m2:g}, {mech.m3:.3g}, {mech.m4:.3g}",
              "sensor from B (m)": f"{ideal.params.get('sensor_distance_m', ACCEL_SENSOR_DISTANCE_M):g}"}
    if clearance_mm > 0:
        try:
            cyc = steady_state_cycle(speed_rpm, clearance_mm, coupler)
            out["cl_angle_deg"] = np.degrees(cyc.crank_angle_rad)
            out["cl_accel_m_s2"] = cyc.follower_accel_m_s2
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


def plot_overlay(analysis, *, path: str | Path | None = None, dpi: int = 100, model: dict | None = None) -> Figure:
    """Overlay figure of a :class:`labrig.analysis.pipeline.SessionAnalysis` (see the module docstring)."""
    prof = analysis.profiles
    if "accel" not in prof:
        raise AnalysisError(f"{analysis.path}: no complete revolution to overlay; record at least two index pulses apart")
    c = analysis.conditions
    speed, clearance, coupler = c.get("speed_rpm"), c.get("clearance_mm"), c.get("coupler")
    if model is None and speed is not None and coupler is not None:
        try:
            model = model_curves(float(speed), float(clearance or 0.0), str(coupler))
        except LabrigError as exc:
            model = {"notes": [f"model unavailable: {exc}"], "params": {}}
    model = model or {"notes": ["session has no conditions: no model"], "params": {}}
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
    ax.legend(loc="upper right", fontsize="x-small", ncol=2)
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
        ax.legend(loc="upper right", fontsize="x-small")
    if "torque" in prof:
        ax = axes[k]
        measured(ax, "torque", "crank torque (N·m)")
        if "kinetostatic_torque_Nm" in model:
            ax.plot(model["kin_angle_deg"], model["kinetostatic_torque_Nm"], color="tab:blue", lw=1.0,
                    label="kinetostatic T2 (ideal joint)")
        if "cl_torque_Nm" in model:
            ax.plot(model["cl_angle_deg"], model["cl_torque_Nm"], color="tab:green", lw=0.6, alpha=0.7,
                    label="clearance model input torque")
        ax.legend(loc="upper right", fontsize="x-small")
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


__all__ = ["plot_overlay", "model_curves"]
