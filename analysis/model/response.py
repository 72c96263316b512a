"""Steady-state one-revolution response of the rig, for the simulated devices and the overlays.

:func:`steady_state_cycle` returns a :class:`CycleResponse` on a crank-angle grid over [0, 2π):

* clearance 0 -> ideal joint: rigid kinematics and kinetostatics, plus the coupler's periodic modal strain
  (analysis/model/flexible.py, ideal_joint_strain);
* clearance > 0 -> forward dynamics with the journal-in-sleeve joint (analysis/model/clearance.py) and, for every
  coupler, ``n_modes`` pinned-pinned bending modes coupled to the chord rotation. The crank turns at constant
  speed for ``settle_revolutions`` revolutions from the centred-journal state; the next (last) revolution is
  returned. A clearance response need not be exactly periodic (impact/rebound sequences can be chaotic); the
  last settled revolution is used as it is and ``params["periodicity_error"]`` reports the relative mismatch
  of the state between its start and end.

Accelerometer signal: acceleration of the follower point ``sensor_distance_m`` from B toward C along the sensor
axis n4 = (-sin θ4, cos θ4) — perpendicular to the follower in the mechanism plane, positive in the
counter-clockwise (increasing θ4) sense; it equals α4 (L4 - d) (the centripetal part is along the follower).
For the clearance joint it is averaged over one sample period (0.244 ms, centred box-car, computed exactly as
(L4 - d)[ω4(t + Δ/2) - ω4(t - Δ/2)]/Δ), which models the acquisition's sample-and-hold of an impact lasting
tens of microseconds; ``params["accel_raw_peak_m_s2"]`` gives the unfiltered peak. :func:`daq_view` adds the
DAQ's ~1.6 kHz anti-alias low-pass (what drivers/simulator.py records); compare that with measured peaks.

Contact law: by default the rig's calibrated law (:func:`~labrig.analysis.model.contact.rig_contact_law`: Flores,
eq. 21 stiffness, e = 0.5, dry friction mu = 0.33); ``law=ContactLaw()`` gives the bare frictionless law.

Impacts (``impact_angles_rad``, ``impact_peak_force_N``): the impacts the recorded signal shows, i.e. the spikes
of daq_view(accel) over the smooth ideal-joint curve of at least VISIBLE_EXCESS_FRACTION x that curve's peak,
grouped over IMPACT_MERGE_RAD and dated at their first contact onset (:func:`visible_impacts`). The simulator
scores impact detectors against this list.

Calls are cached (functools.lru_cache); every returned object is shared — do not modify its arrays.
"""
from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from labrig.errors import UsageError
from labrig.rig import (ACCEL_MASS_KG, ACCEL_SENSOR_DISTANCE_M, ACCEL_TILT_RAD, CRANK_DIRECTION,
                        DAQ_BANDWIDTH_HZ, DAQ_CHAIN_PHASE, IDENTIFIED_RIG, JOURNAL_ON, NOMINAL_CONDITIONS, NOMINAL_SPEEDS_RPM,
                        SAMPLE_PERIOD_S, Conditions)

from .chain import (CHAIN_PHASES, CHAIN_STOPBAND, EPISODE_RINGDOWN_LEVEL, daq_view, episode_gap_s,  # noqa: F401
                    lowpass_periodic, minimum_phase_gain)
from .clearance import ClearanceJoint, JOURNAL_RADIUS_M, simulate
from .contact import ContactLaw, rig_contact_law
from .episodes import contact_episodes, episode_impacts, episode_windows, subvisible_events, transients  # noqa: F401
from .flexible import BucklingWarning, beam_modes, check_buckling, ideal_joint_strain, strain_midspan
from .kinematics import kinematics
from .kinetostatics import kinetostatics
from .mechanism import COUPLERS, Mechanism, Spring, default_mechanism, mirrored, rig_mechanism, with_follower_mass

DEFAULT_SENSOR_DISTANCE_M = ACCEL_SENSOR_DISTANCE_M
#: an impact is listed when its acceleration spike stands out of the smooth rigid-body (ideal-joint) curve by
#: at least this fraction of that curve's own peak |a| (docs/model.md §D5, "Impacts")
VISIBLE_EXCESS_FRACTION = 1.0
#: ... and it is listed as a sub-visible event (neither required nor false, docs/model.md §D13) from this fraction
#: of that peak: below it the clearance revolution's ordinary departure from the curve (the coupler's modal
#: ringing, the journal's offset) runs together over a fifth to a third of the revolution
SUBVISIBLE_EXCESS_FRACTION = 0.5
#: spikes within this crank rotation after an impact's first spike are its rebounds and ringing (one impact)
IMPACT_MERGE_RAD = math.radians(10.0)
#: contact onsets up to this crank rotation after an impact's last spike still belong to it (grid, box-car)
IMPACT_LEAD_RAD = math.radians(1.0)
#: ... and from this time before its first spike: the recorded peak (DAQ filter, rebound in persistent
#: contact) comes up to ~0.8 ms after the first contact onset
IMPACT_CAUSE_LEAD_S = 1.5e-3
#: impact rules of :func:`steady_state_cycle`: ``"spikes"`` (:func:`visible_impacts`) or ``"episodes"``
#: (:func:`contact_episodes`: one bounce train = one impact)
IMPACT_RULES = ("spikes", "episodes")


@dataclass
class CycleResponse:
    """One steady-state crank revolution (arrays on ``crank_angle_rad``, n >= 3600 points over [0, 2π))."""

    speed_rpm: float
    clearance_mm: float
    coupler: str
    crank_angle_rad: np.ndarray
    follower_accel_m_s2: np.ndarray
    input_torque_Nm: np.ndarray
    strain_top_microstrain: np.ndarray
    strain_bottom_microstrain: np.ndarray
    contact_force_N: np.ndarray
    impact_angles_rad: np.ndarray
    impact_peak_force_N: np.ndarray
    params: dict
    #: per-contact detail of the returned revolution, in time order (clearance joint only; empty otherwise):
    #: crank angle of each contact's onset and end (rad in [0, 2π)), its peak normal force (N)
    contact_onset_angle_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_end_angle_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_peak_force_N: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: crank rotation each impact's burst lasts (rad; with the "episodes" rule: first contact to the last one's
    #: end plus the ring-down gap, or to a gap after the last one's onset when it slides on for longer than
    #: the gap (:func:`episode_windows`); empty with the "spikes" rule)
    impact_span_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: visible transients without a contact (the "episodes" rule only; :func:`transients`, docs/model.md §D12):
    #: angle where each first stands out of the ideal-joint curve by the threshold (rad), its crank rotation to
    #: the chain's ring-down after it (rad) and its size (m/s²): recorded, but not impacts
    transient_angles_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    transient_span_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    transient_excess_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: events below the visibility threshold down to SUBVISIBLE_EXCESS_FRACTION x the ideal-joint peak (the
    #: "episodes" rule only; :func:`subvisible_events`, docs/model.md §D13): angle (rad), span (rad), size (m/s²),
    #: kind ("episode": a contact episode; "transient": no contact)
    subvisible_angles_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    subvisible_span_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    subvisible_excess_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    subvisible_kind: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U9"))


def steady_state_cycle(conditions: Conditions | float = NOMINAL_CONDITIONS, clearance_mm: float | None = None,
                       coupler: str | None = None,
                       mech: Mechanism | None = None, *, settle_revolutions: int = 3, n_grid: int = 3600,
                       sensor_distance_m: float = DEFAULT_SENSOR_DISTANCE_M, n_modes: int | None = None,
                       law: ContactLaw | None = None, direction: int = CRANK_DIRECTION,
                       journal_on: str = JOURNAL_ON, accel_mass_kg: float = ACCEL_MASS_KG,
                       accel_tilt_rad: float = ACCEL_TILT_RAD, impacts: str = "spikes",
                       bandwidth_hz: float = DAQ_BANDWIDTH_HZ, chain_phase: str = "zero") -> CycleResponse:
    """Steady-state response over one crank revolution.

    Parameters
    ----------
    conditions : :class:`labrig.rig.Conditions` (crank speed rpm, the thesis' clearance = sleeve diameter -
        journal diameter in mm, 0 -> ideal joint, coupler), or a crank speed (rpm) followed by
        ``clearance_mm`` and ``coupler`` (defaults: the nominal ones); the values are validated by
        :class:`~labrig.rig.Conditions` (ConfigError, exit 2). The coupler is ignored when ``mech`` is given
        with a coupler.
    mech : mechanism (default ``rig_mechanism(coupler)``: the thesis' mechanism with the rig's gravity)
    settle_revolutions : revolutions simulated before the returned one
    n_grid : grid points per revolution (>= 3600)
    sensor_distance_m : accelerometer distance from B toward C (m)
    n_modes : coupler bending modes; None (default) -> the coupler's own (``Coupler.modes``: 0 for the rigid
        steel-5mm, the converged number for the flexible bars); 0 = rigid coupler, strain then zero
    law : contact law (default :func:`~labrig.analysis.model.contact.rig_contact_law`, the calibrated rig law;
        ``ContactLaw()`` is the bare frictionless literature law)
    direction : 1 = crank counter-clockwise (default), -1 = clockwise. Computed exactly as the mirror image
        (:func:`~labrig.analysis.mechanism.mirrored`) turning counter-clockwise; the returned arrays are in the
        clockwise rig's own frame and crank angle.
    journal_on : ``"coupler"`` (default) or ``"follower"``: the link that carries the journal at B
    accel_mass_kg : accelerometer + mount mass added to the follower at the sensor (kg; default 0)
    accel_tilt_rad : sensor axis tilt from the follower normal n4 toward -e4 (toward C) (rad; default 0)
    impacts : the impact rule (:data:`IMPACT_RULES`): ``"spikes"`` (default, :func:`visible_impacts`: spikes of
        the recorded signal grouped over 10°) or ``"episodes"`` (:func:`contact_episodes`: a bounce train whose
        contacts follow each other within the chain's ring-down is one impact, dated at its first contact)
    bandwidth_hz : the measurement chain's bandwidth (Hz) the impacts are seen through (:func:`daq_view`)
    chain_phase : that chain's phase (:data:`CHAIN_PHASES`): ``"zero"`` (default) or ``"minimum"`` (causal);
        it decides which impacts are visible and, with ``impacts="episodes"``, the episode gap
    """
    if isinstance(conditions, Conditions):
        if clearance_mm is not None or coupler is not None:
            raise TypeError("give Conditions or (speed_rpm, clearance_mm, coupler), not both")
        if not conditions.known:
            raise UsageError(f"the model needs known conditions, got {conditions}; state them (labrig annotate)")
    else:
        conditions = Conditions.checked(
            where="model", speed_rpm=conditions,
            clearance_mm=NOMINAL_CONDITIONS.clearance_mm if clearance_mm is None else clearance_mm,
            coupler=NOMINAL_CONDITIONS.coupler if coupler is None else coupler)
    if chain_phase not in CHAIN_PHASES:
        raise UsageError(f"chain_phase must be one of {', '.join(CHAIN_PHASES)}, not {chain_phase!r}")
    if impacts not in IMPACT_RULES:
        raise UsageError(f"impacts must be one of {', '.join(IMPACT_RULES)}, not {impacts!r}")
    if direction not in (1, -1):
        raise UsageError(f"direction must be 1 (counter-clockwise) or -1 (clockwise), not {direction!r}")
    if mech is None:
        mech = rig_mechanism(conditions.coupler)
    if not 0.0 < sensor_distance_m < mech.L4:
        raise UsageError(f"sensor_distance_m must lie on the follower (0, {mech.L4}) m")
    mech = with_follower_mass(mech, float(accel_mass_kg), mech.L4 - sensor_distance_m)
    if n_modes is None:
        n_modes = mech.coupler.modes if mech.coupler is not None else 0
    args = (conditions, mech if direction == 1 else mirrored(mech), int(settle_revolutions), int(n_grid),
            float(sensor_distance_m), int(n_modes), law or rig_contact_law(), str(journal_on),
            float(accel_tilt_rad) * direction,   # the mirror image's sensor tilts the other way
            impacts, float(bandwidth_hz), str(chain_phase))
    if direction == 1:
        return _cached_cycle(*args)
    return _clockwise(_cached_cycle(*args))


def device_cycle(speed_rpm: float, clearance_mm: float, coupler: str) -> CycleResponse:
    """The rig model the simulated devices run (drivers/simulator.py) and the session analysis compares impact
    angles with: the pre-identification model — uniform coupler bars with two bending modes each (the rigid
    reference too) and the one-point contact law. The impact detector and its tests are tuned to its one
    impact per revolution; the identified rig (:func:`identified_cycle`, docs/model.md §D9) shows several on
    the rigid bar. The devices play it with ``sim://rig?model=identified``, whose impacts are contact episodes
    (docs/model.md §D11); it is not their default because the detector does not yet reach its targets against
    those episodes (docs/analysis.md §2.2)."""
    mech = default_mechanism(coupler, uniform_coupler=True)
    return steady_state_cycle(speed_rpm, clearance_mm, coupler, mech, n_modes=2, direction=1, journal_on="coupler")


def identified_cycle(speed_rpm: float, clearance_mm: float, coupler: str, *, spring: Spring | None = None,
                     **kw) -> CycleResponse:
    """:func:`steady_state_cycle` of the rig as identified (labrig.rig.IDENTIFIED_RIG, docs/model.md §D9):
    gravity in the plane, crank direction, journal side, friction and restitution; ``spring`` attached
    between coupler and follower (default none). Record it with
    ``daq_view(in_rotation_sense(cycle).follower_accel_m_s2, ..., bandwidth_hz=IDENTIFIED_RIG["bandwidth_hz"],
    phase=DAQ_CHAIN_PHASE)`` (a causal chain runs forward in time). Its impacts are contact episodes seen
    through that chain (``impacts="episodes"``, :func:`contact_episodes`; docs/model.md §D11, §D12): with
    restitution 0.9 the journal bounces in trains, and a train is one impact."""
    r = IDENTIFIED_RIG
    kw.setdefault("impacts", "episodes")
    kw.setdefault("bandwidth_hz", r["bandwidth_hz"])
    kw.setdefault("chain_phase", DAQ_CHAIN_PHASE)
    law = rig_contact_law(friction=r["friction"], restitution=r["restitution"])
    mech = rig_mechanism(coupler, identified=True)
    if spring is not None:
        mech = replace(mech, spring=spring)
    return steady_state_cycle(speed_rpm, clearance_mm, coupler, mech, law=law,
                              direction=r["direction"], journal_on=r["journal_on"], accel_mass_kg=r["accel_mass_kg"],
                              **kw)


def _clockwise(m: CycleResponse) -> CycleResponse:
    """The clockwise rig's cycle from its mirror image's: angles negated (grid index i -> -i mod n), the
    pseudo-scalars (sensor acceleration along the ccw normal, torque) and the y components change sign, the
    faces swap. Its own inverse: applied to a clockwise cycle it gives the mirror image back."""
    n = m.crank_angle_rad.size
    idx = (-np.arange(n)) % n
    force = m.contact_force_N[idx] * np.array([1.0, -1.0])

    def neg(a: np.ndarray) -> np.ndarray:
        return np.mod(2 * math.pi - np.asarray(a, dtype=float), 2 * math.pi)

    order = np.argsort(neg(m.impact_angles_rad))
    span = m.impact_span_rad[order] if m.impact_span_rad.size else m.impact_span_rad
    direction = -m.params.get("direction", 1)
    params = dict(m.params, direction=direction)
    if direction == -1:
        params["mirror_of"] = "counter-clockwise mirror image"
    else:
        params.pop("mirror_of", None)
    t_order = np.argsort(neg(m.transient_angles_rad))
    s_order = np.argsort(neg(m.subvisible_angles_rad))
    return CycleResponse(m.speed_rpm, m.clearance_mm, m.coupler, m.crank_angle_rad, -m.follower_accel_m_s2[idx],
                         -m.input_torque_Nm[idx], m.strain_bottom_microstrain[idx], m.strain_top_microstrain[idx],
                         force, neg(m.impact_angles_rad)[order], m.impact_peak_force_N[order], params,
                         neg(m.contact_onset_angle_rad), neg(m.contact_end_angle_rad), m.contact_peak_force_N, span,
                         neg(m.transient_angles_rad)[t_order], m.transient_span_rad[t_order],
                         m.transient_excess_m_s2[t_order], neg(m.subvisible_angles_rad)[s_order],
                         m.subvisible_span_rad[s_order], m.subvisible_excess_m_s2[s_order], m.subvisible_kind[s_order])


def in_rotation_sense(m: CycleResponse) -> CycleResponse:
    """The cycle on the crank angle counted in the crank's own sense of rotation (increasing with time), as a
    recording measures it from the index pulse. A counter-clockwise cycle is returned as it is; a clockwise one
    (``params["direction"] == -1``, whose arrays are on the thesis' counter-clockwise angle, which *decreases*
    with time) as its mirror image: angle psi = 2 pi - theta, acceleration along the mirrored sensor axis,
    torque in the sense of rotation. The simulated devices play this (drivers/simulator.py), so their signal
    runs forward in time: a bounce train starts with its first contact."""
    return _clockwise(m) if m.params.get("direction", 1) == -1 else m


@functools.lru_cache(maxsize=64)
def _cached_cycle(conditions: Conditions, mech, settle_revolutions, n_grid, sensor_distance_m, n_modes,
                  law, journal_on="coupler", accel_tilt_rad=0.0, impacts="spikes",
                  bandwidth_hz=DAQ_BANDWIDTH_HZ, chain_phase="zero") -> CycleResponse:
    speed_rpm, clearance_mm, coupler = conditions.speed_rpm, conditions.clearance_mm, conditions.coupler
    if n_grid < 3600:
        raise UsageError("n_grid must be >= 3600")
    if settle_revolutions < 0:
        raise UsageError("settle_revolutions must be >= 0")
    cname = mech.coupler.name if mech.coupler is not None else coupler
    w2 = conditions.crank_rad_s
    T = 2 * math.pi / w2
    grid = np.arange(n_grid) * (2 * math.pi / n_grid)
    r_sensor = mech.L4 - sensor_distance_m
    params = {"speed_rpm": speed_rpm, "clearance_mm": clearance_mm, "radial_clearance_m": conditions.radial_clearance_m,
              "coupler": cname, "sensor_distance_m": sensor_distance_m, "n_modes": n_modes,
              "settle_revolutions": settle_revolutions, "L1": mech.L1, "L2": mech.L2, "L3": mech.L3,
              "L4": mech.L4, "m2": mech.m2, "m3": mech.m3, "m4": mech.m4, "I2": mech.I2, "I3": mech.I3,
              "I4": mech.I4, "gravity": mech.gravity, "sensor_axis": "n4 = (-sin th4, cos th4), ccw positive",
              "accel_filter": "none (ideal joint)" if clearance_mm == 0 else "0.244 ms centred box-car",
              "journal_on": journal_on, "accel_tilt_rad": accel_tilt_rad, "direction": 1,
              "gravity_angle": mech.gravity_angle}
    ct, st_ = math.cos(accel_tilt_rad), math.sin(accel_tilt_rad)
    if mech.coupler is not None and n_modes > 0:
        bm = beam_modes(mech.coupler, mech.L3, n_modes)
        params["coupler_modes_hz"] = tuple(float(f) for f in bm.frequency_hz)
        params["euler_load_N"] = float(bm.euler_load_N[0])
    if clearance_mm == 0.0:
        kin = kinematics(mech, grid, w2)
        fr = kinetostatics(mech, grid, w2)
        accel = (ct * kin.alpha4 - st_ * kin.omega4**2) * r_sensor
        if mech.coupler is not None and n_modes > 0:
            st = ideal_joint_strain(mech, speed_rpm, n_modes=n_modes, n_grid=n_grid)
            top, bot = st.strain_top_microstrain, st.strain_bottom_microstrain
            params["buckling_ratio"] = st.buckling_ratio
        else:
            top = bot = np.zeros(n_grid)
        params["model"] = "ideal joint: rigid kinematics + kinetostatics + periodic modal strain"
        params["accel_raw_peak_m_s2"] = float(np.abs(accel).max())
        return CycleResponse(speed_rpm, clearance_mm, cname, grid, accel, fr.T2, top, bot,
                             np.zeros((n_grid, 2)), np.zeros(0), np.zeros(0), params)
    joint = ClearanceJoint(clearance_m=conditions.radial_clearance_m, journal_radius_m=JOURNAL_RADIUS_M, law=law,
                           journal_on=journal_on)
    nm = n_modes if mech.coupler is not None else 0
    t_start = settle_revolutions * T
    tg = t_start + grid / w2
    half = 0.5 * SAMPLE_PERIOD_S
    t_all = np.concatenate((tg, tg - half, tg + half))
    order = np.argsort(t_all, kind="stable")
    t_sorted = t_all[order]
    t_end = t_start + T + half
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BucklingWarning)
        res = simulate(mech, joint, speed_rpm, t_end, t_out=t_sorted, n_modes=nm)
    inv = np.empty_like(order)
    inv[order] = np.arange(order.size)
    i0, im, ip = inv[:n_grid], inv[n_grid:2 * n_grid], inv[2 * n_grid:]
    # the radial (centripetal) part of a tilted sensor: -omega4² r at the centre of the box-car
    accel = r_sensor * (ct * (res.omega4[ip] - res.omega4[im]) / SAMPLE_PERIOD_S - st_ * res.omega4[i0] ** 2)
    raw = (ct * res.alpha4[i0] - st_ * res.omega4[i0] ** 2) * r_sensor
    if nm > 0:
        bm = beam_modes(mech.coupler, mech.L3, nm)
        top, bot = strain_midspan(res.modal_q[i0], bm)
        params["buckling_ratio"] = check_buckling(res.axial_compression_N[i0], bm, cname, warn_ratio=1.0)
    else:
        top = bot = np.zeros(n_grid)
    # impacts as the recorded signal shows them: spikes of the DAQ view over the smooth ideal-joint curve
    kin_i = kinematics(mech, grid, w2)
    accel_ideal = (ct * kin_i.alpha4 - st_ * kin_i.omega4**2) * r_sensor
    threshold = VISIBLE_EXCESS_FRACTION * float(np.abs(accel_ideal).max())
    # (the mirror image of a clockwise rig turns counter-clockwise: here time runs with the grid's angle)
    seen, seen_ideal = (daq_view(x, speed_rpm, bandwidth_hz=bandwidth_hz, phase=chain_phase) for x in (accel, accel_ideal))
    ang, pk, excess = visible_impacts(seen, seen_ideal, threshold, (res.onset_t_s - t_start) * w2,
                                      res.onset_peak_force_N, res.normal_force_N[i0],
                                      cause_lead_rad=max(3 * IMPACT_LEAD_RAD, w2 * IMPACT_CAUSE_LEAD_S))
    in_rev = (res.onset_t_s >= t_start) & (res.onset_t_s < t_start + T)
    contacts = ((res.onset_t_s[in_rev] - t_start) * w2, (res.onset_end_t_s[in_rev] - t_start) * w2,
                res.onset_peak_force_N[in_rev])
    span = np.zeros(0)
    tr = (np.zeros(0),) * 3
    sub = (np.zeros(0),) * 3 + (np.zeros(0, dtype="<U9"),)
    gap_s = episode_gap_s(bandwidth_hz, phase=chain_phase)
    if impacts == "episodes":
        params["impact_spikes_deg"] = tuple(float(v) for v in np.degrees(ang))
        on_s, end_s = res.onset_t_s - t_start, res.onset_end_t_s - t_start
        ang, pk, excess, span = episode_impacts(seen - seen_ideal, threshold, on_s, end_s, res.onset_peak_force_N,
                                                w2, gap_s)
        # a causal chain answers a contact from its onset on (half a sample early: the box-car); a zero-phase
        # one from its pre-ringing, up to the cause lead before it
        lead_s = 0.5 * SAMPLE_PERIOD_S if chain_phase == "minimum" else IMPACT_CAUSE_LEAD_S
        tr = transients(seen - seen_ideal, threshold, episode_windows(on_s, end_s, gap_s, lead_s), w2, gap_s)
        params["subvisible_floor_m_s2"] = floor = SUBVISIBLE_EXCESS_FRACTION * float(np.abs(accel_ideal).max())
        sub = subvisible_events(seen - seen_ideal, threshold, floor, on_s, end_s, w2, gap_s, lead_s, (tr[0], tr[2]))
    y_s = np.array([res.theta4[i0[0]], res.omega4[i0[0]]])
    # state one revolution later from the last grid point extrapolated is not available; compare with the
    # first point of the revolution against the end of the previous one via the wrap of the grid
    y_e = np.array([res.theta4[i0[-1]] + res.omega4[i0[-1]] * (T / n_grid), res.omega4[i0[-1]]])
    scale = np.array([np.ptp(res.theta4[i0]), np.ptp(res.omega4[i0])]) + 1e-30
    params.update({
        "model": "clearance joint: DOPRI5 (numba) forward dynamics, modal coupler",
        "contact_model": law.model, "contact_stiffness_N_per_m_pow_n": joint.stiffness(), "contact_exponent": law.exponent,
        "restitution": law.restitution, "friction": law.friction, "journal_radius_m": JOURNAL_RADIUS_M,
        "accel_raw_peak_m_s2": float(np.abs(raw).max()),
        "contact_force_peak_N": float(pk.max()) if pk.size else 0.0,
        "impact_rule": (f"spikes of daq_view(follower_accel_m_s2) over the ideal-joint curve >= "
                        f"{VISIBLE_EXCESS_FRACTION:g} x its peak |a|, grouped over {math.degrees(IMPACT_MERGE_RAD):g}"
                        f" deg, dated at their first contact onset (from {IMPACT_CAUSE_LEAD_S * 1e3:g} ms before)"
                        if impacts == "spikes" else
                        f"contact episodes: contacts less than {gap_s * 1e3:.2f} ms apart (the {bandwidth_hz:g} Hz "
                        f"{chain_phase}-phase chain's ring-down to {EPISODE_RINGDOWN_LEVEL:g} of its peak) are one impact, dated at the "
                        f"first contact, kept when their excess over the ideal-joint curve through the chain is >= "
                        f"{VISIBLE_EXCESS_FRACTION:g} x its peak |a|"),
        "impact_bandwidth_hz": bandwidth_hz, "chain_phase": chain_phase, "episode_gap_s": gap_s,
        "impact_visibility_threshold_m_s2": threshold,
        "impact_excess_m_s2": tuple(float(x) for x in excess),
        "periodicity_error": float(np.max(np.abs(y_e - y_s) / scale)),
        "n_steps": res.stats["n_steps"],
    })
    return CycleResponse(speed_rpm, clearance_mm, cname, grid, accel, res.input_torque_Nm[i0], top, bot,
                         res.contact_force_N[i0], ang, pk, params, np.mod(contacts[0], 2 * math.pi),
                         np.mod(contacts[1], 2 * math.pi), contacts[2], span, tr[0], tr[2], tr[1], *sub)


def visible_impacts(accel: np.ndarray, accel_ideal: np.ndarray, threshold: float, onset_angle_rad: np.ndarray,
                    onset_peak_force_N: np.ndarray, normal_force_N: np.ndarray,
                    merge_rad: float = IMPACT_MERGE_RAD, lead_rad: float = IMPACT_LEAD_RAD,
                    cause_lead_rad: float = 3 * IMPACT_LEAD_RAD):
    """Impacts of one steady revolution as the accelerometer shows them: the spikes of the acceleration signal.

    ``accel``, ``accel_ideal`` and ``normal_force_N`` are the clearance and ideal-joint signals and the contact
    normal force on the crank grid theta = 2 pi i / n of a (periodic) revolution; ``onset_angle_rad`` are the
    crank angles of the contact onsets relative to the start of that revolution (a few before it may be
    negative) and ``onset_peak_force_N`` their peak normal forces.

    1. Spikes: local maxima of the excess |accel - accel_ideal| that reach ``threshold``.
    2. Spikes within ``merge_rad`` of crank rotation after the first spike of a group are its rebounds and
       ringing: one impact per group (groups wrap round the revolution). The window counts from the group's
       first contact onset when that comes later than its first spike (the anti-alias filter's pre-ringing
       precedes the contact), so a burst is not split by its own pre-echo.
    3. Cause: the contact onsets from ``cause_lead_rad`` before the group's first spike (the recorded peak
       lags the first contact by up to ~0.8 ms: DAQ filter, rebound into persistent contact) to ``lead_rad``
       after its last one. The impact's angle is that of the first of them (the rebounds follow it) and its
       force their largest peak normal force. A group without an onset is a transfer in permanent contact
       (the normal force dips but stays positive); its angle is that of its first spike and its force the
       largest grid value of the normal force in the window.

    No flight-angle or approach-speed threshold is used: what counts is the spike in the signal.
    Returns (angle, rad in [0, 2 pi); peak normal force, N; excess, m/s^2), one entry per impact, by angle.
    """
    n = accel.size
    dth = 2 * math.pi / n
    theta = np.arange(n) * dth
    x = np.abs(np.asarray(accel) - np.asarray(accel_ideal))
    xl, xr = np.roll(x, 1), np.roll(x, -1)
    spikes = np.flatnonzero((x >= threshold) & (x >= xl) & (x > xr))
    if spikes.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    a = theta[spikes]
    gaps = np.diff(np.append(a, a[0] + 2 * math.pi))
    first = (int(np.argmax(gaps)) + 1) % a.size           # start after the largest gap: no group straddles it
    order = np.roll(np.arange(a.size), -first)
    a_unw = np.unwrap(a[order], period=2 * math.pi) if a.size > 1 else a[order]
    a_unw = a_unw - 2 * math.pi * math.floor(a_unw[0] / (2 * math.pi))
    groups = []
    for k, ang in zip(order, a_unw):
        if groups and ang - groups[-1][0] <= merge_rad:
            groups[-1][1] = ang
            groups[-1][2].append(k)
        else:
            groups.append([ang, ang, [k]])
    th_on = np.asarray(onset_angle_rad, dtype=float)
    pk_on = np.asarray(onset_peak_force_N, dtype=float)
    fn = np.asarray(normal_force_N, dtype=float)

    def first_onset(a0: float, a1: float) -> float | None:
        cand = [t + shift for shift in (-2 * math.pi, 0.0, 2 * math.pi)
                for t in th_on if a0 - cause_lead_rad <= t + shift <= a1 + lead_rad]
        return min(cand) if cand else None

    # a burst starts at its contact, not at the filter's pre-ringing before it: a group whose first spike
    # lies within merge_rad of the previous group's first contact onset is more ringing of that impact
    merged = []
    for g in groups:
        if merged:
            on = first_onset(merged[-1][0], merged[-1][1])
            if on is not None and g[0] - on <= merge_rad:
                merged[-1][1] = g[1]
                merged[-1][2].extend(g[2])
                continue
        merged.append(g)
    groups = merged
    angles, peaks, excess = [], [], []
    for a0, a1, members in groups:
        best = int(spikes[max(members, key=lambda k: x[spikes[k]])])
        cand_t, cand_f = [], []
        for shift in (-2 * math.pi, 0.0, 2 * math.pi):
            sel = (th_on + shift >= a0 - cause_lead_rad) & (th_on + shift <= a1 + lead_rad)
            cand_t.extend(th_on[sel] + shift)
            cand_f.extend(pk_on[sel])
        if cand_t:
            ang, force = min(cand_t), float(max(cand_f))
        else:
            ang = a0
            i0, i1 = int(math.floor((a0 - cause_lead_rad) / dth)), int(math.ceil(a1 / dth))
            force = float(fn[np.arange(i0, i1 + 1) % n].max())
        angles.append(math.fmod(ang + 4 * math.pi, 2 * math.pi))
        peaks.append(force)
        excess.append(float(x[best]))
    order = np.argsort(angles)
    return np.asarray(angles)[order], np.asarray(peaks)[order], np.asarray(excess)[order]


#: tolerance and mode limit of the convergence check on the number of bending modes
MODE_TOLERANCE = 0.03
MAX_CHECKED_MODES = 8


def mode_convergence(coupler: str, tol: float = MODE_TOLERANCE, max_modes: int = MAX_CHECKED_MODES,
                     speeds_rpm: Sequence[float] = NOMINAL_SPEEDS_RPM, clearance_mm: float = 1.0,
                     law: ContactLaw | None = None) -> tuple[int, dict[int, np.ndarray]]:
    """Number of bending modes a flexible coupler needs (docs/model.md, "Number of modes").

    For n = 1..``max_modes`` modes the peaks that are compared with the thesis are computed at every speed:
    the recorded acceleration (:func:`daq_view`) and the mid-span strain at ``clearance_mm``, and the strain
    with ideal joints. The answer is the smallest n for which the peaks of n, n+1, ..., ``max_modes`` modes all
    lie within ``tol`` (relative) of the ``max_modes`` values. Returns (n, {modes: peaks}).

    Raises
    ------
    UsageError
        A rigid coupler (it has no modes), or no n converges within ``max_modes``.
    """
    mech = default_mechanism(coupler)
    if mech.coupler.rigid:
        raise UsageError(f"{coupler} is the rigid reference coupler: it has no bending modes")
    table = {}
    for n in range(1, max_modes + 1):
        row = []
        for rpm in speeds_rpm:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", BucklingWarning)
                c = steady_state_cycle(rpm, clearance_mm, coupler, law=law, n_modes=n)
                i = steady_state_cycle(rpm, 0.0, coupler, n_modes=n)
            row += [np.abs(daq_view(c.follower_accel_m_s2, rpm)).max(), np.abs(c.strain_top_microstrain).max(),
                    np.abs(i.strain_top_microstrain).max()]
        table[n] = np.array(row)
    ref = table[max_modes]
    dev = {n: float(np.max(np.abs(v / ref - 1))) for n, v in table.items()}
    for n in range(1, max_modes + 1):
        if all(dev[m] <= tol for m in range(n, max_modes + 1)):
            return n, table
    raise UsageError(f"{coupler}: the peaks do not converge to {tol:.0%} within {max_modes} modes")


#: thesis §5.1.3 / §5.1.5, steel-5mm coupler, peak follower acceleration (m/s²) by (clearance mm, rpm)
_S1, _S2, _S3 = NOMINAL_SPEEDS_RPM
THESIS_ACCEL_STEEL5 = {(0.0, _S1): 100.0, (0.0, _S2): 250.0, (0.0, _S3): 500.0, (0.5, _S1): 250.0,
                       (0.5, _S2): 600.0, (1.0, _S1): 400.0, (1.0, _S2): 1000.0, (1.0, _S3): 1500.0}
#: the single point the rig contact law (contact.RIG_FRICTION) was calibrated on
CALIBRATION_POINT = (1.0, _S1)


def thesis_table(law: ContactLaw | None = None) -> str:
    """Steel-5mm peak follower acceleration, model (as recorded: box-car + DAQ anti-alias) vs thesis."""
    lw = law or rig_contact_law()
    k = "eq. 21" if lw.stiffness is None else f"{lw.stiffness:.3g}"
    lines = [f"steel-5mm peak |a| (m/s²) through the DAQ anti-alias filter, model / thesis (ratio); contact law "
             f"{lw.model}, K {k}, n {lw.exponent:g}, e {lw.restitution:g}, mu {lw.friction:g}",
             "clearance   277 rpm               415 rpm               554 rpm"]
    for c in (0.0, 0.5, 1.0):
        row = []
        for rpm in NOMINAL_SPEEDS_RPM:
            r = steady_state_cycle(rpm, c, "steel-5mm", law=law)
            a = np.abs(daq_view(r.follower_accel_m_s2, rpm) if c else r.follower_accel_m_s2).max()
            ref = THESIS_ACCEL_STEEL5.get((c, rpm))
            cell = f"{a:5.0f} / {ref:5.0f} ({a / ref:4.2f})" if ref else f"{a:5.0f} /     –       "
            row.append(cell + ("*" if (c, rpm) == CALIBRATION_POINT else " "))
        lines.append(f"{c:4.1f} mm     " + "  ".join(row))
    lines.append("(* calibration point; impacts per revolution: "
                 + ", ".join(f"{rpm:g}/{c:g}: "
                             f"{steady_state_cycle(rpm, c, 'steel-5mm', law=law).impact_angles_rad.size}"
                             for c in (0.5, 1.0) for rpm in NOMINAL_SPEEDS_RPM) + ")")
    return "\n".join(lines)


def comparison_table() -> str:
    """Model-vs-thesis numbers used in docs/model.md (``python -m labrig.analysis.model.response``)."""

    lines = [thesis_table(), "",
             "follower acceleration peak |a| (m/s²): through the DAQ anti-alias filter "
             "(box-car only in brackets)",
             "coupler        clearance   277 rpm          415 rpm          554 rpm"]
    for cpl in ("steel-5mm", "aluminium-4mm", "aluminium-3mm", "steel-2mm", "steel-1.5mm"):
        for c in (0.0, 0.5, 1.0):
            row = []
            for rpm in NOMINAL_SPEEDS_RPM:
                r = steady_state_cycle(rpm, c, cpl)
                d = daq_view(r.follower_accel_m_s2, rpm) if c else r.follower_accel_m_s2
                row.append(f"{np.abs(d).max():6.0f} [{np.abs(r.follower_accel_m_s2).max():6.0f}]")
            lines.append(f"{cpl:<14} {c:4.1f} mm   " + "  ".join(row))
    lines.append("")
    lines.append("mid-span strain peak |eps| (microstrain), ideal joint / 1 mm clearance")
    for cpl in COUPLERS:
        row = []
        for rpm in NOMINAL_SPEEDS_RPM:
            a = np.abs(steady_state_cycle(rpm, 0.0, cpl).strain_top_microstrain).max()
            b = np.abs(steady_state_cycle(rpm, 1.0, cpl).strain_top_microstrain).max()
            row.append(f"{a:6.0f} / {b:6.0f}")
        lines.append(f"{cpl:<14} " + "   ".join(row))
    lines.append("")
    lines.append("contact force peak over the cycle |Fx|, |Fy| (N), 1 mm clearance")
    for cpl in ("steel-5mm", "aluminium-3mm", "steel-2mm"):
        row = []
        for rpm in NOMINAL_SPEEDS_RPM:
            f = steady_state_cycle(rpm, 1.0, cpl).contact_force_N
            row.append(f"{np.abs(f[:, 0]).max():5.0f}, {np.abs(f[:, 1]).max():5.0f}")
        lines.append(f"{cpl:<14} " + "   ".join(row))
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    print(comparison_table())
