"""Clearance-joint dynamics (analysis/clearance.py) and the steady-state cycle (analysis/response.py)."""
import math

import numpy as np
import pytest

from labrig.analysis.clearance import ClearanceJoint, Drive, impact_events, simulate
from labrig.analysis.contact import ContactLaw
from labrig.analysis.kinematics import kinematics
from labrig.analysis.kinetostatics import kinetostatics, predicted_impact_angles
from labrig.analysis.mechanism import default_mechanism
from labrig.analysis.response import steady_state_cycle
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
    mech = default_mechanism("steel-2mm")
    rpm = 554.0
    peaks = {}
    for nm in (0, 2):
        res = simulate(mech, ClearanceJoint(0.5e-3, law=PERIODIC_LAW), rpm, 6 * _rev(rpm), n_modes=nm)
        sel = res.onset_t_s > 2 * _rev(rpm)
        peaks[nm] = res.onset_peak_force_N[sel].max()
    assert peaks[2] < 0.8 * peaks[0]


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
    assert np.max(np.abs(cyc.strain_top_microstrain)) > 1.0
    assert np.allclose(cyc.strain_top_microstrain, -cyc.strain_bottom_microstrain)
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
    # the mean drive torque must supply the dissipation: mean power > 0
    assert np.mean(cyc.input_torque_Nm) > np.mean(ideal.input_torque_Nm)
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
