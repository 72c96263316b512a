"""``labrig model simulate``: a model run written in the session format ("model session").

The clearance-joint model (:mod:`labrig.analysis.model.clearance`, coupler modes from
:mod:`labrig.analysis.model.flexible`) is integrated on the rig's 0.244 ms sample clock and stored like a
recording — same channel names and physical units where the model has them (``accel``, ``tach``),
plus what only a model knows (input torque, contact force, journal path, phase) — so it can be
inspected, analysed and overlaid with the same tools. Values are stored as int32 counts with a fine
fixed scale (the session format keeps raw integers plus a linear calibration).
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from labrig.errors import UsageError
from labrig.rig import (ACCEL_SENSOR_DISTANCE_M, NOMINAL_CONDITIONS, SAMPLE_PERIOD_NS, SAMPLE_PERIOD_S, Conditions,
                        check_number)
from labrig.session import ChannelSpec, SessionWriter
from labrig.rig import DAQ_BANDWIDTH_HZ

#: (name, physical_name, units, scale per count)
MODEL_CHANNELS = (
    ("accel", "accel_m_s2", "m/s^2", 1e-3),
    ("tach", "crank_speed_rpm", "rpm", 1e-4),
    ("input_torque", "input_torque_Nm", "N*m", 1e-6),
    ("strain", "strain_microstrain", "microstrain", 1e-3),
    ("strain_bottom", "strain_bottom_microstrain", "microstrain", 1e-3),
    ("contact_force_x", "contact_force_x_N", "N", 1e-4),
    ("contact_force_y", "contact_force_y_N", "N", 1e-4),
    ("journal_x", "journal_x_m", "m", 1e-9),
    ("journal_y", "journal_y_m", "m", 1e-9),
    ("phase", "contact_phase", "1", 1.0),
)
SENSOR_DISTANCE_M = ACCEL_SENSOR_DISTANCE_M
#: longest model session (s): the integrator keeps every half-sample state in memory
MAX_MODEL_DURATION_S = 600.0


def simulate_model_session(output: str | Path, conditions: Conditions = NOMINAL_CONDITIONS, *, duration_s: float = 1.0,
                           mech=None, echo: Callable[[str], None] | None = None) -> dict:
    """Integrate the model for ``duration_s`` (s, 0 < d <= :data:`MAX_MODEL_DURATION_S`) at ``conditions`` and
    write it as a session; returns a summary dict."""
    from labrig.analysis.model.clearance import ClearanceJoint, impact_events, simulate
    from labrig.analysis.model.contact import rig_contact_law
    from labrig.analysis.model.response import lowpass_periodic
    from labrig.analysis.model.flexible import BucklingWarning, beam_modes, strain_midspan
    from labrig.analysis.model.kinematics import kinematics
    from labrig.analysis.model.mechanism import default_mechanism

    if not isinstance(conditions, Conditions) or not conditions.known:
        raise UsageError(f"a model session needs known conditions (labrig.rig.Conditions), got {conditions!r}")
    speed_rpm, clearance_mm, coupler = conditions.speed_rpm, conditions.clearance_mm, conditions.coupler
    check_number(duration_s, "model duration", 0.0, MAX_MODEL_DURATION_S, lo_open=True, unit="s", where="--duration")
    mech = mech or default_mechanism(coupler)
    n = int(round(duration_s / SAMPLE_PERIOD_S))
    t = np.arange(n) * SAMPLE_PERIOD_S
    w2 = conditions.crank_rad_s
    r_sensor = mech.L4 - SENSOR_DISTANCE_M
    n_modes = mech.coupler.modes if mech.coupler is not None else 0      # 0 for the rigid steel-5mm
    modes = beam_modes(mech.coupler, mech.L3, n_modes) if n_modes > 0 else None
    impacts_t = np.zeros(0)
    energy_residual = None      # ideal joints dissipate nothing: there is no dissipation to measure it against
    if clearance_mm == 0:
        kin = kinematics(mech, w2 * t, w2)
        from labrig.analysis.model.flexible import ideal_joint_strain

        st = ideal_joint_strain(mech, speed_rpm, n_modes=n_modes) if modes is not None else None
        phase_angle = np.mod(w2 * t, 2 * math.pi)
        grid = np.linspace(0, 2 * math.pi, st.strain_top_microstrain.size, endpoint=False) if st else None
        from labrig.analysis.model.kinetostatics import kinetostatics

        forces = kinetostatics(mech, w2 * t, w2)
        values = {
            "accel": kin.alpha4 * r_sensor,
            "tach": np.full(n, speed_rpm),
            "input_torque": forces.T2,
            "strain": np.interp(phase_angle, grid, st.strain_top_microstrain, period=2 * math.pi) if st else np.zeros(n),
            "strain_bottom": np.interp(phase_angle, grid, st.strain_bottom_microstrain, period=2 * math.pi) if st else np.zeros(n),
            "contact_force_x": forces.R43[:, 0], "contact_force_y": forces.R43[:, 1],  # on the journal, by the follower
            "journal_x": np.zeros(n), "journal_y": np.zeros(n), "phase": np.ones(n),
        }
        model = "ideal joint: rigid kinematics + kinetostatics + periodic modal strain"
    else:
        joint = ClearanceJoint(clearance_m=conditions.radial_clearance_m, law=rig_contact_law())
        # output on a half-sample grid: a sampled accelerometer sees the acceleration averaged over its
        # sample period (as in labrig.analysis.model.response), i.e. the change of velocity across the period
        t_half = np.arange(2 * n + 1) * (0.5 * SAMPLE_PERIOD_S)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BucklingWarning)
            full = simulate(mech, joint, speed_rpm, t_half[-1], t_out=t_half,
                            n_modes=n_modes)
        res = full
        at = slice(0, 2 * n, 2)
        v_sensor = full.omega4 * r_sensor
        accel = np.empty(n)
        accel[1:] = (v_sensor[3:2 * n:2] - v_sensor[1:2 * n - 2:2]) / SAMPLE_PERIOD_S
        accel[0] = full.alpha4[0] * r_sensor
        # and behind the DAQ's anti-alias filter (0.4 fs), like a recording (the record wraps at its ends)
        accel = lowpass_periodic(accel, DAQ_BANDWIDTH_HZ * n * SAMPLE_PERIOD_S)
        top, bottom = strain_midspan(res.modal_q[at], modes) if modes is not None else (np.zeros(n), np.zeros(n))
        values = {
            "accel": accel,
            "tach": res.omega2[at] * 60 / (2 * math.pi),
            "input_torque": res.input_torque_Nm[at],
            "strain": top, "strain_bottom": bottom,
            "contact_force_x": res.contact_force_N[at, 0], "contact_force_y": res.contact_force_N[at, 1],
            "journal_x": res.journal_xy_m[at, 0], "journal_y": res.journal_xy_m[at, 1],
            "phase": res.phase[at],
        }
        impacts_t = impact_events(res)[1]
        energy_residual = res.energy_residual_fraction
        model = (f"clearance joint ({res.stats.get('method')}, rig contact law, friction {joint.law.friction}), "
                 f"{n_modes} coupler modes; accel box-car + 0.4 fs anti-alias like the DAQ")
    specs = [ChannelSpec(name=name, physical_name=phys, units=units, scale=scale, offset=0.0, raw_dtype="int32",
                         sensor="model", calibration={"scale_per_count": scale, "source": "labrig model"})
             for name, phys, units, scale in MODEL_CHANNELS]
    raw = np.column_stack([np.rint(np.asarray(values[name], dtype=np.float64) / scale) for name, _, _, scale in MODEL_CHANNELS])
    raw = np.clip(raw, -2**31 + 1, 2**31 - 1).astype(np.int32)
    crank_index = np.flatnonzero(np.diff(np.floor(w2 * t / (2 * math.pi)))) + 1
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    params = {"model": model, "speed_rpm": speed_rpm, "clearance_mm": clearance_mm, "coupler": coupler,
              "sensor_distance_m": SENSOR_DISTANCE_M, "n_modes": n_modes, "L1": mech.L1, "L2": mech.L2,
              "L3": mech.L3, "L4": mech.L4, "m2": mech.m2, "m3": mech.m3, "m4": mech.m4, "I2": mech.I2,
              "I3": mech.I3, "I4": mech.I4}
    with SessionWriter(output, specs, sample_period_ns=SAMPLE_PERIOD_NS, rig=params,
                       conditions=conditions,
                       notes="model session (labrig model simulate)", transport_urls=["model://labrig"],
                       simulated=True, devices={"model": {"device": "labrig mechanism model", **params}},
                       journal=False) as writer:
        writer.append(0, raw)
        writer.add_events("crank_index", crank_index)
        writer.write_truth({"impact_t_s": np.asarray(impacts_t, dtype=np.float64),
                            "impact_crank_angle_deg": np.degrees(np.mod(w2 * np.asarray(impacts_t), 2 * math.pi))},
                           {"source": "labrig model", "model": params})
    summary = {"path": str(output), "n_samples": n, "duration_s": n * SAMPLE_PERIOD_S, "model": model,
               "peak_accel_m_s2": float(np.abs(values["accel"]).max()),
               "peak_contact_force_N": float(np.hypot(values["contact_force_x"], values["contact_force_y"]).max()),
               "peak_abs_strain_microstrain": float(np.abs(values["strain"]).max()),
               "impacts": int(len(impacts_t)),
               # max |crank work + axial work - change of mechanical energy - dissipation| / dissipation
               "energy_residual_fraction": energy_residual}
    if echo:
        echo(f"{output}: {n} samples of {model}; peak accel {summary['peak_accel_m_s2']:.0f} m/s^2, "
             f"peak contact force {summary['peak_contact_force_N']:.0f} N, "
             f"{summary['impacts']} model impacts (contact events, stored as the session's truth)"
             + ("" if energy_residual is None else f", energy residual {energy_residual:.1e} of the dissipation"))
    return summary
