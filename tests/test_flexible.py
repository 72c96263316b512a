"""Flexible coupler (analysis/model/flexible.py): modes, quasi-static strain, trends, buckling check."""
import math
import warnings

import numpy as np
import pytest
from scipy.integrate import quad

from labrig.analysis.model.flexible import (BucklingWarning, bar_mass_per_length, beam_modes, check_buckling,
                                      ideal_joint_strain, natural_frequencies_fd, strain_midspan)
from labrig.analysis.model.kinematics import kinematics
from labrig.analysis.model.mechanism import COUPLERS, default_mechanism
from labrig.analysis.model.response import steady_state_cycle

L3 = 0.380


@pytest.mark.parametrize("name", list(COUPLERS))
def test_frequencies_closed_form_and_finite_difference(name):
    c = COUPLERS[name]
    bm = beam_modes(c, L3, 3)
    EI = c.youngs_modulus_Pa * c.width_m * c.thickness_m**3 / 12
    rhoA = c.density_kg_m3 * c.width_m * c.thickness_m
    f_formula = np.array([k**2 * math.pi / (2 * L3**2) * math.sqrt(EI / rhoA) for k in (1, 2, 3)])
    assert np.allclose(bm.frequency_hz, f_formula, rtol=1e-12)
    fd = natural_frequencies_fd(c, L3, 3, n_nodes=300)
    assert np.allclose(fd, f_formula, rtol=2e-3)
    assert bm.euler_load_N[0] == pytest.approx(math.pi**2 * EI / L3**2)


def test_fd_eigen_converges_at_second_order():
    c = COUPLERS["steel-2mm"]
    exact = beam_modes(c, L3, 1).frequency_hz[0]
    e1 = abs(natural_frequencies_fd(c, L3, 1, n_nodes=50)[0] - exact)
    e2 = abs(natural_frequencies_fd(c, L3, 1, n_nodes=101)[0] - exact)
    assert 3.0 < e1 / e2 < 5.0


def test_modal_constants_by_quadrature():
    c = COUPLERS["aluminium-3mm"]
    bm = beam_modes(c, L3, 4)
    rhoA = bar_mass_per_length(c)
    for k in range(1, 5):
        def phi(x, k=k):
            return math.sin(k * math.pi * x / L3)

        assert bm.S[k - 1] == pytest.approx(quad(lambda x: rhoA * phi(x), 0, L3)[0], abs=1e-12)
        assert bm.H[k - 1] == pytest.approx(quad(lambda x: rhoA * x * phi(x), 0, L3)[0], abs=1e-12)
        assert bm.modal_mass == pytest.approx(quad(lambda x: rhoA * phi(x) ** 2, 0, L3)[0])


def test_strain_quasi_static_limit_matches_beam_theory():
    # far below the first mode the modal strain equals the static simply-supported beam under the
    # d'Alembert load p(x) = -rhoA (n3·a_A + alpha3 x):  M(L/2) = p0 L²/8 + p1 L³/16, eps_top = (t/2) M/EI
    mech = default_mechanism("steel-1.5mm")
    rpm = 20.0
    st = ideal_joint_strain(mech, rpm, n_modes=3, n_grid=3600)
    w2 = rpm * 2 * math.pi / 60
    kin = kinematics(mech, st.crank_angle_rad, w2)
    th3 = kin.theta3
    aA = -mech.L2 * w2**2 * np.stack((np.cos(st.crank_angle_rad), np.sin(st.crank_angle_rad)), axis=1)
    an = -aA[:, 0] * np.sin(th3) + aA[:, 1] * np.cos(th3)
    c = mech.coupler
    rhoA = bar_mass_per_length(c)
    EI = c.youngs_modulus_Pa * c.width_m * c.thickness_m**3 / 12
    M = -rhoA * an * L3**2 / 8 - rhoA * kin.alpha3 * L3**3 / 16
    expected = 0.5 * c.thickness_m * M / EI * 1e6
    assert np.max(np.abs(expected)) > 0.5                 # not a vacuous comparison
    assert np.allclose(st.strain_top_microstrain, expected, atol=0.02 * np.max(np.abs(expected)))


def test_strain_grows_with_speed_and_falls_with_thickness():
    res = {}
    for name in COUPLERS:
        for rpm in (277.0, 415.0, 554.0):
            res[name, rpm] = np.max(np.abs(steady_state_cycle(rpm, 0.0, name).strain_top_microstrain))
    for name, c in COUPLERS.items():
        if c.rigid:                     # the rigid reference bar has no modes, hence no bending strain
            assert res[name, 277.0] == res[name, 415.0] == res[name, 554.0] == 0.0
        else:
            assert res[name, 277.0] < res[name, 415.0] < res[name, 554.0]
    for rpm in (277.0, 415.0, 554.0):
        assert res["aluminium-4mm", rpm] < res["aluminium-3mm", rpm]
        assert res["steel-5mm", rpm] < res["steel-2mm", rpm] < res["steel-1.5mm", rpm]
    # thesis orders of magnitude (Al-4mm ~50/100/200 microstrain, Al-3 ~400 and steel-1.5 > 2000 at 554)
    assert 20 < res["aluminium-4mm", 277.0] < 150
    assert 100 < res["aluminium-4mm", 554.0] < 500


def test_faces_are_opposite_and_sign_convention():
    bm = beam_modes(COUPLERS["steel-2mm"], L3, 2)
    q = np.array([[1e-4, 0.0]])          # first mode bulging toward +n3 -> w'' < 0 -> +n3 face stretched
    top, bot = strain_midspan(q, bm)
    assert top[0] > 0 and bot[0] == -top[0]
    assert top[0] == pytest.approx(0.5 * 2e-3 * (math.pi / L3) ** 2 * 1e-4 * 1e6)
    # the second mode has a node at mid-span
    assert strain_midspan(np.array([[0.0, 1e-3]]), bm)[0][0] == pytest.approx(0.0, abs=1e-9)


def test_buckling_check_warns():
    bm = beam_modes(COUPLERS["steel-1.5mm"], L3, 1)
    assert bm.euler_load_N[0] < 100.0                          # slender steel bar: ~76 N
    with pytest.warns(BucklingWarning, match="exceeds the Euler load"):
        r = check_buckling(np.array([0.0, 1.2 * bm.euler_load_N[0]]), bm, "steel-1.5mm")
    assert r == pytest.approx(1.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_buckling(np.array([1.0]), bm) < 0.5
    strong = beam_modes(COUPLERS["steel-5mm"], L3, 1)
    assert strong.euler_load_N[0] > 30 * bm.euler_load_N[0]


def test_geometric_stiffness_changes_strain():
    mech = default_mechanism("steel-1.5mm")
    with_p = ideal_joint_strain(mech, 554.0, geometric_stiffness=True)
    without = ideal_joint_strain(mech, 554.0, geometric_stiffness=False)
    assert not np.allclose(with_p.strain_top_microstrain, without.strain_top_microstrain)
    assert with_p.floquet_max < 1.0


# ------------------------------------------------- flexible coupler with the clearance joint (energy, pin force)
from labrig.analysis.model.clearance import ClearanceJoint, Drive, simulate  # noqa: E402
from labrig.analysis.model.contact import rig_contact_law  # noqa: E402


@pytest.mark.parametrize("drive", [False, True], ids=["constant-speed", "dc-motor"])
@pytest.mark.parametrize("name", list(COUPLERS))
def test_energy_balance_closes_for_every_coupler(name, drive):
    # crank work + axial work = change of mechanical energy + contact damping + friction + modal damping,
    # with 2 bending modes, gravity on, 1 mm clearance at 415 rpm (impacts every revolution)
    mech = default_mechanism(name, g=9.81)
    res = simulate(mech, ClearanceJoint(0.5e-3, law=rig_contact_law()), 415, 0.3, n_modes=2,
                   drive=Drive() if drive else None)
    D = res.dissipated_J[-1]
    assert res.dissipated_damping_J[-1] > 0.05 * D and res.dissipated_friction_J[-1] > 0.3 * D   # impacts, sliding
    assert res.dissipated_modal_J[-1] > 0.03 * D                     # the modes take part
    assert res.energy_residual_fraction <= 1e-3
    # not vacuous: leaving the modal damping out of the account breaks it
    assert np.max(np.abs(res.energy_residual_J + res.dissipated_modal_J)) > 1e-2 * D
    if drive:
        speed = res.omega2 * 60 / (2 * math.pi)
        assert np.ptp(speed) > 0.5 and abs(speed[res.t_s > 0.15].mean() - 415) < 5


def test_energy_balance_with_spring_on_a_flexible_coupler():
    # the spring acts at its attachment point deflected by the bending modes (w(b3) n3)
    mech = default_mechanism("steel-2mm", b3=0.19, b4=0.128)
    res = simulate(mech, ClearanceJoint(0.5e-3, law=rig_contact_law()), 415, 0.3, n_modes=3)
    assert res.energy_residual_fraction <= 1e-3


def _coupler_momentum(res, mech, modes):
    """Linear momentum of the deformed coupler (kg m/s), from the outputs: m3 v_A + m3 rg3 ω3 n3
    + Σ S_k (q'_k n3 - q_k ω3 e3)."""
    th2, w2, th3, w3 = res.theta2, res.omega2, res.theta3, res.omega3
    vA = mech.L2 * w2[:, None] * np.stack((-np.sin(th2), np.cos(th2)), axis=1)
    e3 = np.stack((np.cos(th3), np.sin(th3)), axis=1)
    n3 = np.stack((-np.sin(th3), np.cos(th3)), axis=1)
    sq = res.modal_q @ modes.S
    sqd = res.modal_qdot @ modes.S
    return mech.m3 * vA + (mech.m3 * mech.rg3 * w3 + sqd)[:, None] * n3 - (sq * w3)[:, None] * e3


@pytest.mark.parametrize("name", list(COUPLERS))
def test_input_torque_is_the_rate_of_the_deformed_coupler_momentum(name):
    # independent of the model's pin-force formula: R_A = dp/dt - F_contact - m3 g from a central difference
    # of the momentum of the deformed coupler, T2 = r_A x R_A (+ crank gravity moment, here g = 0), except in the
    # few samples of each impact
    mech = default_mechanism(name)
    dt = 1e-5
    t = np.arange(0.0, 0.25, dt)
    res = simulate(mech, ClearanceJoint(0.5e-3, law=rig_contact_law()), 415, t[-1], t_out=t, n_modes=2)
    modes = beam_modes(mech.coupler, mech.L3, 2)
    p = _coupler_momentum(res, mech, modes)
    rA = mech.L2 * np.stack((np.cos(res.theta2), np.sin(res.theta2)), axis=1)[2:-2]

    def torque_fd(step):        # central difference over ±step samples
        RA = (p[2 + step:p.shape[0] - 2 + step] - p[2 - step:p.shape[0] - 2 - step]) / (2 * step * dt) \
            - res.contact_force_N[2:-2]
        return rA[:, 0] * RA[:, 1] - rA[:, 1] * RA[:, 0]

    T2_fd, T2_fd2 = torque_fd(1), torque_fd(2)
    T2 = res.input_torque_Nm[2:-2]
    scale = np.abs(T2).max()
    # where the difference quotient is accurate (its own error, (D_2h - D_h)/3, below 1e-4 of the scale):
    # everywhere but the few samples of each impact
    ok = (np.abs(T2_fd2 - T2_fd) / 3 < 1e-4 * scale) & (t[2:-2] > 0.05)
    assert ok.sum() > 0.9 * (t[2:-2] > 0.05).sum()
    rms = np.sqrt(np.mean((T2_fd[ok] - T2[ok]) ** 2))
    assert rms < 5e-4 * np.abs(T2[ok]).max()
    # the modal momentum terms matter: the force without them (−α3 e3 ΣSq − 2ω3 e3 ΣSq' − ω3² n3 ΣSq) misses
    sl = slice(2, -2)
    th3, w3 = res.theta3[sl], res.omega3[sl]
    e3 = np.stack((np.cos(th3), np.sin(th3)), axis=1)
    n3 = np.stack((-np.sin(th3), np.cos(th3)), axis=1)
    sq, sqd = (res.modal_q @ modes.S)[sl], (res.modal_qdot @ modes.S)[sl]
    missing = -(res.alpha3[sl] * sq + 2 * w3 * sqd)[:, None] * e3 - (w3**2 * sq)[:, None] * n3
    T2_old = T2 - (rA[:, 0] * missing[:, 1] - rA[:, 1] * missing[:, 0])
    assert np.sqrt(np.mean((T2_fd[ok] - T2_old[ok]) ** 2)) > 10 * rms
