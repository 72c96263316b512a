"""Clearance-joint dynamics (analysis/model/clearance.py) and the steady-state cycle (analysis/model/response.py)."""
import math

import numpy as np
import pytest

from labrig.analysis.model.clearance import ClearanceJoint, Drive, impact_events, simulate
from labrig.analysis.model.contact import ContactLaw, rig_contact_law
from labrig.analysis.model.kinematics import kinematics
from labrig.analysis.model.kinetostatics import kinetostatics, predicted_impact_angles
from labrig.analysis.model.mechanism import default_mechanism
from labrig.analysis.model.response import steady_state_cycle
from labrig.errors import UsageError

MECH = default_mechanism("steel-5mm")
#: periodic regime (one ejection per revolution repeats exactly): dry friction mu = 0.1
PERIODIC_LAW = ContactLaw(friction=0.1, restitution=0.5)


def _rev(rpm):
    return 60.0 / rpm


def test_energy_bookkeeping_closes():
    law = ContactLaw(friction=0.1, restitution=0.5)
    res = simulate(MECH, ClearanceJoint(0.5e-3, law=law), 415, 0.5)
    W = res.work_crank_J
    dE = res.energy_J - res.energy_J[0]
    Dd, Df = res.dissipated_damping_J, res.dissipated_friction_J
    assert Dd[-1] > 1e-3 and Df[-1] > 1e-3                       # both mechanisms active
    # the integrands are >= 0; the quadratures are monotone up to the local error allowed per step
    # (rtol 1e-7 of |D| over ~2e4 steps, i.e. < 2e-3 of the total)
    for D in (Dd, Df):
        assert np.all(np.maximum.accumulate(D) - D <= 1e-3 * D[-1])
    residual = W - dE - Dd - Df
    assert np.max(np.abs(residual)) < 1e-3 * (Dd[-1] + Df[-1])
    # the check is not vacuous: leaving out friction breaks it
    assert np.max(np.abs(W - dE - Dd)) > 0.5 * Df[-1]


def test_energy_bookkeeping_with_gravity_and_spring():
    mech = default_mechanism("steel-5mm", g=9.81, b3=0.362, b4=0.031)
    res = simulate(mech, ClearanceJoint(0.25e-3, law=ContactLaw(friction=0.05)), 277, 0.3)
    residual = res.work_crank_J - (res.energy_J - res.energy_J[0]) - res.dissipated_damping_J \
        - res.dissipated_friction_J
    scale = np.ptp(res.energy_J) + res.dissipated_damping_J[-1]
    assert np.max(np.abs(residual)) < 1e-3 * scale


def _moving_average(x, k):
    return np.convolve(x, np.ones(k) / k, mode="valid")


def test_small_clearance_converges_to_kinetostatics():
    rpm = 277.0
    errs_T, errs_F = [], []
    for c in (0.5e-3, 0.05e-3, 0.005e-3, 0.0005e-3):
        res = simulate(MECH, ClearanceJoint(c), rpm, 4 * _rev(rpm))
        sel = res.t_s > 2 * _rev(rpm)
        ref = kinetostatics(MECH, res.theta2[sel], res.omega2[sel])
        # 2 deg crank moving average removes the ~10 kHz contact-spring vibration
        k = int(round(math.radians(2.0) / (res.omega2[0] * (res.t_s[1] - res.t_s[0]))))
        dT = _moving_average(res.input_torque_Nm[sel], k) - _moving_average(ref.T2, k)
        dF = np.hypot(_moving_average(res.contact_force_N[sel, 0] - ref.R43[:, 0], k),
                      _moving_average(res.contact_force_N[sel, 1] - ref.R43[:, 1], k))
        errs_T.append(np.max(np.abs(dT)) / np.max(np.abs(ref.T2)))
        errs_F.append(np.max(dF) / np.max(np.linalg.norm(ref.R43, axis=1)))
    assert errs_T[0] > errs_T[1] > errs_T[2] > errs_T[3]
    assert errs_F[0] > errs_F[1] > errs_F[2] > errs_F[3]
    # roughly linear in the clearance once the journal stays in contact: > 3x smaller per decade
    assert errs_T[3] < errs_T[2] / 3 and errs_F[3] < errs_F[2] / 3
    assert errs_T[3] < 0.05 and errs_F[3] < 0.05
    assert errs_T[0] > 0.5                                  # a 1 mm joint is far from the ideal one


def test_halving_tolerances_changes_peak_force_little():
    rpm = 277.0
    peaks = []
    for rtol, atol_a, atol_r in ((1e-7, 1e-10, 1e-6), (5e-8, 5e-11, 5e-7)):
        res = simulate(MECH, ClearanceJoint(0.5e-3, law=PERIODIC_LAW), rpm, 4 * _rev(rpm), rtol=rtol,
                       atol_angle=atol_a, atol_rate=atol_r)
        sel = res.onset_t_s > 2 * _rev(rpm)
        peaks.append(res.onset_peak_force_N[sel].max())
    assert peaks[0] > 100.0
    assert abs(peaks[1] - peaks[0]) / peaks[1] < 0.02


def test_numba_and_solve_ivp_paths_agree():
    rpm = 554.0
    T = 0.12
    a = simulate(MECH, ClearanceJoint(0.5e-3), rpm, T, method="numba")
    b = simulate(MECH, ClearanceJoint(0.5e-3), rpm, T, method="DOP853")
    assert b.stats["method"] == "solve_ivp-DOP853"
    # before the chaotic divergence the trajectories coincide
    early = a.t_s < 0.1
    assert np.max(np.abs(a.theta4[early] - b.theta4[early])) < 1e-6
    assert a.onset_t_s[0] == pytest.approx(b.onset_t_s[0], abs=1e-6)
    assert a.onset_peak_force_N[0] == pytest.approx(b.onset_peak_force_N[0], rel=0.01)


def test_two_impacts_per_revolution_near_moment_sign_changes_at_277rpm():
    rpm = 277.0
    n_rev = 22
    res = simulate(MECH, ClearanceJoint(0.5e-3), rpm, n_rev * _rev(rpm))
    ang, t, pk = impact_events(res, t_min=2 * _rev(rpm))
    per_rev = ang.size / (n_rev - 2)
    assert 1.5 <= per_rev <= 3.0                            # thesis: two impacts per revolution
    pred = predicted_impact_angles(MECH, rpm)
    dist = np.array([np.min(np.abs(np.angle(np.exp(1j * (a - pred))))) for a in ang])
    assert np.mean(dist < math.radians(40.0)) >= 0.75
    # both force reversals (M_A sign changes near 58 deg and 325 deg) produce impacts in most revolutions
    for target in (58.0, 325.0):
        r = pred[int(np.argmin(np.abs(np.angle(np.exp(1j * (pred - math.radians(target)))))))]
        near = np.abs(np.angle(np.exp(1j * (ang - r)))) < math.radians(40.0)
        assert near.sum() >= 0.5 * (n_rev - 2)
    assert np.all(pk > 50.0)


def test_peaks_grow_with_speed_and_clearance():
    table = {}
    for c in (0.125e-3, 0.25e-3, 0.5e-3):
        for rpm in (277.0, 415.0, 554.0):
            res = simulate(MECH, ClearanceJoint(c, law=PERIODIC_LAW), rpm, 4 * _rev(rpm))
            late = res.t_s > 2 * _rev(rpm)
            sel = res.onset_t_s > 2 * _rev(rpm)
            table[c, rpm] = (res.onset_peak_force_N[sel].max(),
                             np.abs(res.follower_sensor_acceleration()[late]).max())
    for c in (0.125e-3, 0.25e-3, 0.5e-3):
        for q in (0, 1):
            assert table[c, 277.0][q] < table[c, 415.0][q] < table[c, 554.0][q]
    for rpm in (277.0, 415.0, 554.0):
        for q in (0, 1):
            assert table[0.125e-3, rpm][q] < table[0.25e-3, rpm][q] < table[0.5e-3, rpm][q]


def test_outputs_consistent():
    res = simulate(MECH, ClearanceJoint(0.5e-3), 415, 0.2, dt_out=0.244e-3)
    assert np.allclose(np.diff(res.t_s), 0.244e-3)
    r = np.linalg.norm(res.journal_xy_m, axis=1)
    assert np.allclose(r - 0.5e-3, res.penetration_m, atol=1e-12)
    assert np.max(r) < 0.5e-3 + 1e-4
    assert np.allclose(np.linalg.norm(res.journal_xy_follower_m, axis=1), r)
    free = res.phase == 0
    assert np.all(res.penetration_m[free] <= 0) and np.all(res.normal_force_N[free] == 0)
    assert np.all(res.contact_force_N[free] == 0)
    assert set(np.unique(res.phase)) <= {0, 1, 2} and np.any(res.phase == 2)
    # follower accelerations from the state agree with finite differences of omega4
    acc = res.follower_sensor_acceleration(0.02)
    fd = np.gradient(res.omega4, res.t_s) * (MECH.L4 - 0.02)
    smooth = (res.phase == 1) & np.roll(res.phase == 1, 1) & np.roll(res.phase == 1, -1)
    assert np.corrcoef(acc[smooth], fd[smooth])[0, 1] > 0.9
    a2 = res.follower_point_acceleration(0.02)
    n4 = np.stack((-np.sin(res.theta4), np.cos(res.theta4)), axis=1)
    assert np.allclose(np.einsum("ij,ij->i", a2, n4), acc)


def test_flexible_coupler_softens_impacts():
    # the bending modes lower the peak contact force, for the bar with its fittings at the pins (the default:
    # the journal then stays in contact at 554 rpm) and for the uniform bar (separated impacts)
    rpm = 554.0
    for uniform in (False, True):
        mech = default_mechanism("steel-2mm", uniform_coupler=uniform)
        peaks = {}
        for nm in (0, mech.coupler.modes):
            res = simulate(mech, ClearanceJoint(0.5e-3, law=PERIODIC_LAW), rpm, 6 * _rev(rpm), n_modes=nm)
            peaks[nm] = res.normal_force_N[res.t_s > 2 * _rev(rpm)].max()
        assert peaks[mech.coupler.modes] < 0.8 * peaks[0], (uniform, peaks)


def test_bad_arguments():
    with pytest.raises(UsageError):
        simulate(MECH, ClearanceJoint(0.0), 277, 0.1)
    with pytest.raises(UsageError):
        simulate(MECH, ClearanceJoint(0.5e-3), -1, 0.1)
    with pytest.raises(UsageError):
        steady_state_cycle(277, 1.0, n_grid=100)


# ---------------------------------------------------------------- response.steady_state_cycle
def test_cycle_ideal_joint_matches_kinematics():
    cyc = steady_state_cycle(415, 0.0, "steel-5mm")
    assert cyc.crank_angle_rad.size == 3600 and cyc.crank_angle_rad[0] == 0.0
    kin = kinematics(MECH, cyc.crank_angle_rad, 415 * 2 * math.pi / 60)
    assert np.allclose(cyc.follower_accel_m_s2, kin.alpha4 * (MECH.L4 - 0.020))
    assert np.all(cyc.contact_force_N == 0) and cyc.impact_angles_rad.size == 0
    assert np.all(cyc.strain_top_microstrain == 0)                 # the rigid reference bar does not bend
    flex = steady_state_cycle(415, 0.0, "steel-2mm")
    assert np.max(np.abs(flex.strain_top_microstrain)) > 1.0
    assert np.allclose(flex.strain_top_microstrain, -flex.strain_bottom_microstrain)
    assert steady_state_cycle(415, 0.0, "steel-5mm") is cyc          # cached


def test_cycle_clearance():
    cyc = steady_state_cycle(277, 1.0, "steel-5mm")
    ideal = steady_state_cycle(277, 0.0, "steel-5mm")
    n = cyc.crank_angle_rad.size
    assert cyc.follower_accel_m_s2.shape == (n,) and cyc.contact_force_N.shape == (n, 2)
    assert cyc.impact_angles_rad.size >= 1
    assert np.all((cyc.impact_angles_rad >= 0) & (cyc.impact_angles_rad < 2 * np.pi))
    assert cyc.impact_peak_force_N.size == cyc.impact_angles_rad.size
    assert np.max(np.abs(cyc.follower_accel_m_s2)) > 2 * np.max(np.abs(ideal.follower_accel_m_s2))
    # the drive supplies the dissipation: over a settled revolution the crank work equals what the contact,
    # friction and modal damping dissipate (the mechanical energy repeats). Checked on the work integrals: the
    # torque sampled on the 0.1 deg grid cannot show it, impact spikes of ~50 us fall between its points.
    T = _rev(277)
    res = simulate(MECH, ClearanceJoint(0.5e-3, law=rig_contact_law()), 277, 4 * T, t_out=np.array([3 * T, 4 * T]),
                   n_modes=cyc.params["n_modes"])
    work, diss = np.diff(res.work_crank_J)[0], np.diff(res.dissipated_J)[0]
    assert work > 0 and abs(np.diff(res.energy_J)[0]) < 1e-2 * diss
    assert work == pytest.approx(diss, rel=1e-2)
    assert cyc.params["radial_clearance_m"] == pytest.approx(0.5e-3)
    assert steady_state_cycle(277, 1.0, "steel-5mm") is cyc


def test_thesis_optimum_spring_removes_impacts():
    # thesis §3.6: with k = 279 N/m at b3 = 0.362 m, b4 = 0.031 m, M_A keeps its sign -> permanent contact
    rpm = 277.0
    sprung = default_mechanism("steel-5mm", b3=0.362, b4=0.031)
    assert predicted_impact_angles(sprung, rpm).size == 0
    res = simulate(sprung, ClearanceJoint(0.5e-3), rpm, 8 * _rev(rpm))
    late = res.t_s > 2 * _rev(rpm)
    ang, _, _ = impact_events(res, t_min=2 * _rev(rpm))
    assert ang.size == 0
    assert np.mean(res.phase[late] == 0) < 0.01
    bare = simulate(MECH, ClearanceJoint(0.5e-3), rpm, 8 * _rev(rpm))
    a_sprung = np.abs(res.follower_sensor_acceleration()[late]).max()
    a_bare = np.abs(bare.follower_sensor_acceleration()[late]).max()
    assert a_sprung < 0.3 * a_bare


def test_dc_motor_flywheel_drive():
    joint = ClearanceJoint(0.5e-3, law=PERIODIC_LAW)
    rpm = 415.0
    runs = {}
    for fly in (0.026, 0.26):
        res = simulate(MECH, joint, rpm, 0.6, drive=Drive(flywheel_kg_m2=fly))
        residual = res.work_crank_J - (res.energy_J - res.energy_J[0]) - res.dissipated_damping_J \
            - res.dissipated_friction_J
        assert np.max(np.abs(residual)) < 1e-3 * (res.dissipated_damping_J[-1] + res.dissipated_friction_J[-1])
        late = res.t_s > 0.3
        speed = res.omega2[late] * 60 / (2 * np.pi)
        assert abs(speed.mean() - rpm) < 0.01 * rpm
        assert np.allclose(np.gradient(res.theta2, res.t_s)[1:-1], res.omega2[1:-1], rtol=1e-3)
        runs[fly] = np.ptp(speed)
    # the load-torque-driven speed fluctuation scales ~ 1/J (J = crank + flywheel + 9 x rotor)
    j_small = MECH.I2 + 0.026 + 9 * 3e-4
    j_big = MECH.I2 + 0.26 + 9 * 3e-4
    assert 0.6 * j_big / j_small < runs[0.026] / runs[0.26] < 1.3 * j_big / j_small
    assert runs[0.026] > 1.0                                  # visible: several rpm at 415 rpm
    # a huge flywheel reproduces the constant-speed model
    a = simulate(MECH, joint, rpm, 0.3, drive=Drive(flywheel_kg_m2=100.0))
    b = simulate(MECH, joint, rpm, 0.3)
    assert np.max(np.abs(a.theta4 - b.theta4)) < 1e-3
    assert a.onset_peak_force_N.max() == pytest.approx(b.onset_peak_force_N.max(), rel=0.01)


# ---------------------------------------------------------------- impacts as the accelerometer shows them
GRID = [(rpm, c) for rpm in (277.0, 415.0, 554.0) for c in (0.5, 1.0)]


def _lowpass_0p4fs(a, rpm):
    # the DAQ's anti-alias filter, written out independently of response.daq_view: brick wall at 0.4 fs
    spec = np.fft.rfft(a)
    k = np.arange(spec.size)
    spec[k > 0.4 / 0.000244 * 60.0 / rpm] = 0.0
    return np.fft.irfft(spec, n=a.size)


def _spikes(x, height):
    """(index, value) of the local maxima of the periodic signal x reaching ``height``."""
    from scipy.signal import find_peaks

    n = x.size
    idx, _ = find_peaks(np.concatenate((x[-5:], x, x[:5])), height=height)
    idx = idx - 5
    idx = np.unique(idx[(idx >= 0) & (idx < n)])
    return idx, x[idx]


def _peak_mismatches(angles_rad, accel, ideal, grid_rad, lo=0.8, hi=1.2):
    """Listed impacts without a spike >= lo x threshold and spikes >= hi x threshold without a listed impact;
    threshold = peak |a| of the ideal-joint curve, a spike = local maximum of |a - a_ideal|; an impact owns the
    spikes from 2 deg before to 16 deg after its angle (its onset; the recorded peak lags it by <= 1.5 ms,
    5 deg at 554 rpm, and its rebounds follow within 10 deg)."""
    thr = np.abs(ideal).max()
    x = np.abs(accel - ideal)
    idx, val = _spikes(x, lo * thr)
    rel = np.degrees(np.angle(np.exp(1j * (grid_rad[idx][:, None] - np.asarray(angles_rad)[None, :]))))
    owned = (rel > -2.0) & (rel < 16.0)                       # (spike, impact)
    missing = [a for j, a in enumerate(angles_rad) if not owned[:, j].any()]
    unlisted = [grid_rad[i] for i, v, o in zip(idx, val, owned) if v >= hi * thr and not o.any()]
    return missing, unlisted


@pytest.mark.parametrize("coupler", ["steel-5mm", "aluminium-4mm", "aluminium-3mm", "steel-2mm", "steel-1.5mm"])
def test_listed_impacts_are_the_acceleration_peaks(coupler):
    counts = {}
    n_dropped_checked = 0
    # on the simulated devices' model (device_cycle), whose impacts the detector is scored against
    from labrig.analysis.model.response import device_cycle

    for rpm, c in GRID:
        cyc = device_cycle(rpm, c, coupler)
        ideal = device_cycle(rpm, 0.0, coupler).follower_accel_m_s2
        th = cyc.crank_angle_rad
        ang = cyc.impact_angles_rad
        assert ang.size == cyc.impact_peak_force_N.size >= 1
        recorded = (_lowpass_0p4fs(cyc.follower_accel_m_s2, rpm), _lowpass_0p4fs(ideal, rpm))
        for acc, ref in ((cyc.follower_accel_m_s2, ideal), recorded):      # as returned, as recorded
            missing, unlisted = _peak_mismatches(ang, acc, ref, th)
            assert not missing, f"{rpm} rpm {c} mm: listed impacts without a peak at {np.degrees(missing)}"
            assert not unlisted, f"{rpm} rpm {c} mm: peaks without an entry at {np.degrees(unlisted)}"
            # the check is not vacuous: a bogus entry half a revolution away, or a dropped clear one, is caught
            assert _peak_mismatches(np.append(ang, ang[0] + np.pi), acc, ref, th)[0]
            excess = np.asarray(cyc.params["impact_excess_m_s2"])
            k = int(np.argmax(excess))
            if excess[k] >= 1.3 * cyc.params["impact_visibility_threshold_m_s2"]:
                assert _peak_mismatches(np.delete(ang, k), acc, ref, th)[1]
                n_dropped_checked += 1
        counts[rpm, c] = ang.size
        # every impact follows the fast M_A reversal near 325 deg (the journal's flight takes 10-25 deg)
        rel = np.degrees(np.mod(ang - math.radians(325.5), 2 * np.pi))
        assert np.all(rel < 30.0), (rpm, c, np.degrees(ang))
    assert n_dropped_checked >= 2 * 3                       # both signal views, at least 3 of the 6 points
    if coupler == "steel-5mm":
        assert set(counts.values()) == {1}                  # one visible impact per revolution (docs §6)


def test_bare_frictionless_law_rattles():
    # mu = 0 leaves the journal's orbit round the sleeve undamped: the rebound chain after the 345 deg impact
    # rattles on through the next 100 deg of crank, giving several visible spikes that are still listed
    # (the simulated devices' coupler model: uniform bar, two modes)
    dev = dict(mech=default_mechanism("steel-5mm", uniform_coupler=True), n_modes=2)
    cyc = steady_state_cycle(554.0, 0.5, "steel-5mm", law=ContactLaw(), **dev)
    ideal = steady_state_cycle(554.0, 0.0, "steel-5mm", **dev).follower_accel_m_s2
    assert cyc.impact_angles_rad.size >= 3
    assert _peak_mismatches(cyc.impact_angles_rad, cyc.follower_accel_m_s2, ideal, cyc.crank_angle_rad) == ([], [])


def test_slow_moment_reversal_is_a_sliding_transfer():
    # at the M_A sign change near 58 deg R34 turns slowly and keeps >= 2.6 N (277 rpm): with the rig's dry
    # friction the journal slides round the sleeve and stays in contact; at 325.5 deg R34 nearly vanishes and
    # turns 130 deg within 4 deg of crank: the journal is ejected and hits the far side
    rpm = 277.0
    th = np.radians(np.arange(0.0, 360.0, 0.5))
    f = kinetostatics(MECH, th, rpm * 2 * np.pi / 60)
    mag = np.hypot(f.R43[:, 0], f.R43[:, 1])
    assert mag[(th > math.radians(40)) & (th < math.radians(90))].min() > 2.0
    assert mag[(th > math.radians(315)) & (th < math.radians(335))].min() < 0.5
    res = simulate(MECH, ClearanceJoint(0.5e-3, law=rig_contact_law()), rpm, 4 * _rev(rpm))
    rev = np.mod(res.theta2, 2 * np.pi)
    late = res.t_s > 2 * _rev(rpm)
    band = late & (rev > math.radians(20)) & (rev < math.radians(150))
    assert np.all(res.phase[band] != 0)                     # never in free flight through the 58 deg reversal
    flight = late & (rev > math.radians(326)) & (rev < math.radians(345))
    assert np.mean(res.phase[flight] == 0) > 0.5            # mostly in flight after the 325.5 deg reversal


def test_identified_rig_reaches_every_thesis_acceleration_point():
    # one parameter set (labrig.rig.IDENTIFIED_RIG) for all conditions: every acceleration point of the thesis
    # within ±30 % and the thesis' ordering (docs/model.md §D9); scored independently of identify.evaluate
    from labrig.analysis.model.contact import hertz_stiffness_eq21
    from labrig.analysis.model.identify import THESIS_POINTS
    from labrig.analysis.model.response import daq_view, identified_cycle
    from labrig.rig import IDENTIFIED_RIG

    bw = IDENTIFIED_RIG["bandwidth_hz"]
    model = {}
    for kind, c, cl, rpm, ref, _ in THESIS_POINTS:
        if kind != "accel":
            continue
        a = identified_cycle(rpm, cl, c).follower_accel_m_s2
        model[c, cl, rpm] = np.abs(daq_view(a, rpm, bandwidth_hz=bw) if cl else a).max()
        assert 0.7 <= model[c, cl, rpm] / ref <= 1.3, (c, cl, rpm, model[c, cl, rpm], ref)
    assert len(model) == 14
    for s in (277.0, 415.0):
        assert model["steel-5mm", 0.0, s] < model["steel-5mm", 0.5, s] < model["steel-5mm", 1.0, s]
    for c in ("steel-5mm", "steel-2mm", "steel-1.5mm"):
        assert model[c, 1.0, 277.0] < model[c, 1.0, 415.0] < model[c, 1.0, 554.0]
        if c != "steel-5mm":
            assert all(model[c, 1.0, s] < model["steel-5mm", 1.0, s] for s in (277.0, 415.0, 554.0))
    cyc = identified_cycle(277, 1.0, "steel-5mm")
    assert cyc.params["friction"] == IDENTIFIED_RIG["friction"] and cyc.params["n_modes"] == 0
    assert cyc.params["contact_stiffness_N_per_m_pow_n"] == pytest.approx(hertz_stiffness_eq21(3.5e-3, 4.0e-3))
    # not vacuous: the thesis' own model facts (no gravity, counter-clockwise) with the same law miss points
    law = rig_contact_law(friction=IDENTIFIED_RIG["friction"], restitution=IDENTIFIED_RIG["restitution"])
    worst = max(max(r, 1 / r) for r in (
        np.abs(daq_view(steady_state_cycle(rpm, cl, c, law=law).follower_accel_m_s2, rpm, bandwidth_hz=bw)).max()
        / ref for kind, c, cl, rpm, ref, _ in THESIS_POINTS if kind == "accel" and cl > 0))
    assert worst > 1.3


def test_device_model_keeps_the_one_point_calibration():
    # the simulated devices' model (device_cycle: uniform bars, two modes, mu = 0.33) at its calibration point
    from labrig.analysis.model.response import CALIBRATION_POINT, THESIS_ACCEL_STEEL5, daq_view, device_cycle

    c, rpm = CALIBRATION_POINT
    a = np.abs(daq_view(device_cycle(rpm, c, "steel-5mm").follower_accel_m_s2, rpm)).max()
    assert a / THESIS_ACCEL_STEEL5[CALIBRATION_POINT] == pytest.approx(1.0, abs=0.1)
    # daq_view is the recorded signal: it low-passes (harmonic 500 of 277 rpm = 2.3 kHz is removed, 923 Hz kept)
    th = np.arange(3600) * 2 * np.pi / 3600
    assert np.abs(daq_view(np.sin(500 * th), 277)).max() < 1e-9
    assert np.allclose(daq_view(np.sin(200 * th), 277), np.sin(200 * th), atol=1e-9)


def test_identified_peak_is_converged_in_the_tolerances():
    # the identified model's recorded peak at 554 rpm / 1 mm (rigid coupler, clockwise, gravity) changes < 0.1 %
    # when the local error tolerances are halved or the step limit quartered; the same box-car + DAQ processing
    # as steady_state_cycle, on the clockwise crank directly (not through the mirror image)
    from labrig.analysis.model.mechanism import rig_mechanism
    from labrig.analysis.model.response import SAMPLE_PERIOD_S, daq_view, identified_cycle
    from labrig.rig import IDENTIFIED_RIG as R

    mech = rig_mechanism("steel-5mm", identified=True)
    law = rig_contact_law(friction=R["friction"], restitution=R["restitution"])
    rpm, T = 554.0, _rev(554.0)
    grid = np.arange(3600) * 2 * np.pi / 3600
    tg = 3 * T + ((-grid) % (2 * np.pi)) / (2 * np.pi / T)          # clockwise: crank angle -omega t
    h = SAMPLE_PERIOD_S / 2
    t_all = np.concatenate((tg - h, tg + h))
    order = np.argsort(t_all)
    peaks = []
    for kw in ({}, dict(rtol=5e-8, atol_angle=5e-11, atol_rate=5e-7), dict(hmax=5e-5)):
        res = simulate(mech, ClearanceJoint(0.5e-3, law=law), rpm, 4 * T + h, t_out=t_all[order], direction=-1, **kw)
        w = np.empty(t_all.size)
        w[order] = res.omega4
        acc = (mech.L4 - 0.020) * (w[3600:] - w[:3600]) / SAMPLE_PERIOD_S
        peaks.append(np.abs(daq_view(acc, rpm, bandwidth_hz=R["bandwidth_hz"])).max())
    ref = np.abs(daq_view(identified_cycle(rpm, 1.0, "steel-5mm").follower_accel_m_s2, rpm,
                          bandwidth_hz=R["bandwidth_hz"])).max()
    assert peaks[0] == pytest.approx(ref, rel=1e-3)
    assert max(abs(p - peaks[0]) for p in peaks) < 1e-3 * peaks[0]
