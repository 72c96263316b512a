"""Kinetostatics of the rigid four-bar: energy/power balance, virtual work, limiting cases, thesis findings."""
from __future__ import annotations

import numpy as np
import pytest

from labrig.analysis.model.kinematics import crank_grid, kinematics, point_on_link, rpm_to_rad_s
from labrig.analysis.model.kinetostatics import (forces_from_kinematics, kinetostatics, predicted_impact_angles,
                                           sign_changes)
from labrig.analysis.model.mechanism import (THESIS_OPTIMUM_SPRING, Spring, default_mechanism, mid_link_spring)

W277 = rpm_to_rad_s(277)
G = 9.81


def energy_and_rate(mech, kin):
    """Total mechanical energy E (J) and its exact time derivative dE/dt (W), from kinematics only."""
    E = np.zeros(len(kin))
    dE = np.zeros(len(kin))
    for link, m, I, rg, w, a in ((2, mech.m2, mech.I2, mech.rg2, kin.omega2, kin.alpha2),
                                 (3, mech.m3, mech.I3, mech.rg3, kin.omega3, kin.alpha3),
                                 (4, mech.m4, mech.I4, mech.rg4, kin.omega4, kin.alpha4)):
        p, v, acc = point_on_link(mech, kin, link, rg)
        E += 0.5 * m * (v**2).sum(1) + 0.5 * I * w**2 + m * mech.gravity * p[:, 1]
        dE += m * (v * acc).sum(1) + I * w * a + m * mech.gravity * v[:, 1]
    if mech.spring is not None:
        sp = mech.spring
        p3, v3, _ = point_on_link(mech, kin, 3, sp.b3)
        p4, v4, _ = point_on_link(mech, kin, 4, sp.b4)
        d, dv = p4 - p3, v4 - v3
        s = np.hypot(d[:, 0], d[:, 1])
        E += 0.5 * sp.k * (s - sp.s0) ** 2
        dE += sp.k * (s - sp.s0) * (d * dv).sum(1) / s
    return E, dE


def varying_motion(t):
    w0, a, nu = W277, 3.0, 7.0
    return w0 * t + a * np.sin(nu * t), w0 + a * nu * np.cos(nu * t), -a * nu**2 * np.sin(nu * t)


CASES = {
    "plain": {},
    "gravity": {"g": G},
    "spring": {"b3": 0.19, "b4": 0.128},
    "spring+gravity": {"b3": 0.362, "b4": 0.031, "g": G},
    "crossed+tilted+offset-cm": {"branch": "crossed", "theta1": 0.4, "rg2": 0.03, "g": G, "b3": 0.3, "b4": 0.2},
    "printed-inertias": {"thesis_printed_inertias": True, "g": G, "b3": 0.19, "b4": 0.128},
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("speed", ["constant", "varying"])
def test_power_balance(case, speed):
    """T2 omega2 = d/dt (kinetic + gravity + spring energy), to rounding error."""
    mech = default_mechanism(**CASES[case])
    if speed == "constant":
        kin = kinematics(mech, crank_grid(0.4), W277)
    else:
        kin = kinematics(mech, *varying_motion(np.linspace(0, 0.5, 700)))
    f = forces_from_kinematics(mech, kin)
    _, dE = energy_and_rate(mech, kin)
    power = f.T2 * kin.omega2
    scale = np.abs(power).max()
    assert np.abs(power - dE).max() < 1e-11 * scale
    # the balance must be able to fail: dropping the coupler inertia breaks it
    wrong = forces_from_kinematics(mech.with_params(I3=0.0), kin)
    assert np.abs(wrong.T2 * kin.omega2 - dE).max() > 1e-3 * scale


def test_power_balance_against_finite_difference_of_energy():
    mech = default_mechanism(g=G, b3=0.362, b4=0.031)
    t = np.linspace(0, 0.4, 500)
    h = 1e-5
    kin = kinematics(mech, *varying_motion(t))
    f = forces_from_kinematics(mech, kin)

    def E(tt):
        return energy_and_rate(mech, kinematics(mech, *varying_motion(tt)))[0]

    dE_fd = (-E(t + 2 * h) + 8 * E(t + h) - 8 * E(t - h) + E(t - 2 * h)) / (12 * h)
    power = f.T2 * kin.omega2
    assert np.abs(power - dE_fd).max() < 1e-7 * np.abs(power).max()


@pytest.mark.parametrize("overrides", [{"g": G}, {"g": G, "b3": 0.362, "b4": 0.031},
                                       {"g": G, "theta1": -0.3, "branch": "crossed", "rg2": 0.02}])
def test_static_torque_is_derivative_of_potential_energy(overrides):
    """omega2 = alpha2 = 0: virtual work, T2 = dV/dtheta2 (gravity and spring potential)."""
    mech = default_mechanism(**overrides)
    th2 = crank_grid(2.0)
    f = kinetostatics(mech, th2, 0.0, 0.0)
    h = 1e-4

    def V(x):
        return energy_and_rate(mech, kinematics(mech, x, 0.0))[0]

    dV = (-V(th2 + 2 * h) + 8 * V(th2 + h) - 8 * V(th2 - h) + V(th2 - 2 * h)) / (12 * h)
    assert np.abs(f.T2 - dV).max() < 1e-8 * np.abs(dV).max()
    assert np.abs(f.T2).max() > 0.01  # not trivially zero


def test_spring_energy_balance_with_massless_links():
    """Massless links, spring only: T2 does exactly the spring's work; zero net work over a revolution."""
    sp = Spring(b3=0.25, b4=0.2, k=500.0, s0=0.05)
    mech = default_mechanism(m2=0, m3=0, m4=0, I2=0, I3=0, I4=0).with_params(spring=sp)
    th2 = crank_grid(0.1)
    f = kinetostatics(mech, th2, W277)
    s = f.spring_length
    V = 0.5 * sp.k * (s - sp.s0) ** 2
    # T2 = dV/dtheta2 (spectral derivative of the periodic potential)
    n = th2.size
    dV = np.fft.irfft(1j * np.fft.rfftfreq(n, 1.0 / n) * np.fft.rfft(V), n)
    assert np.abs(f.T2 - dV).max() < 1e-9 * np.abs(dV).max()
    assert abs(np.sum(f.T2) * (2 * np.pi / n)) < 1e-12 * np.abs(f.T2).max()
    # the spring force is k (s - s0) along B3 -> B4 and acts on the coupler
    assert np.allclose(np.hypot(*f.spring_force.T), sp.k * np.abs(s - sp.s0))


def test_massless_links_give_zero_forces():
    mech = default_mechanism(m2=0, m3=0, m4=0, I2=0, I3=0, I4=0, g=G)
    f = kinetostatics(mech, crank_grid(1.0), W277, 5.0)
    for arr in (f.R12, f.R32, f.R43, f.R14, f.T2, f.moment_A):
        assert np.abs(arr).max() == 0.0


def test_closed_form_matches_batched_9x9_solve():
    mech = default_mechanism(**CASES["crossed+tilted+offset-cm"])
    kin = kinematics(mech, *varying_motion(np.linspace(0, 0.3, 300)))
    a = forces_from_kinematics(mech, kin, method="closed")
    b = forces_from_kinematics(mech, kin, method="matrix")
    for name in ("R12", "R32", "R43", "R14", "T2", "moment_A"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.abs(x - y).max() < 1e-10 * np.abs(x).max()


def test_whole_mechanism_momentum_balance_and_third_law():
    """External forces on links 2-4 together: R12 + R14 + sum(m g) + (spring internal) = sum(m aG)."""
    mech = default_mechanism(g=G, b3=0.3, b4=0.1)
    kin = kinematics(mech, *varying_motion(np.linspace(0, 0.3, 200)))
    f = forces_from_kinematics(mech, kin)
    total = np.zeros((len(kin), 2))
    for link, m, rg in ((2, mech.m2, mech.rg2), (3, mech.m3, mech.rg3), (4, mech.m4, mech.rg4)):
        total += m * (point_on_link(mech, kin, link, rg)[2] - np.array([0.0, -G]))
    assert np.allclose(f.R12 + f.R14, total, atol=1e-12 * np.abs(total).max())
    assert np.array_equal(f.R34, -f.R43)
    # M_A = AB x R34 by definition
    AB = point_on_link(mech, kin, 3, mech.L3)[0] - point_on_link(mech, kin, 3, 0.0)[0]
    assert np.allclose(f.moment_A, AB[:, 0] * f.R34[:, 1] - AB[:, 1] * f.R34[:, 0])


def test_inertial_forces_scale_with_speed_squared():
    mech = default_mechanism()
    th2 = crank_grid(1.0)
    f1, f2 = kinetostatics(mech, th2, W277), kinetostatics(mech, th2, 2 * W277)
    assert np.allclose(f2.T2, 4 * f1.T2, rtol=1e-12, atol=1e-12)
    assert np.allclose(f2.moment_A, 4 * f1.moment_A, rtol=1e-12, atol=1e-12)
    # sign changes of M_A are then speed-independent without gravity or spring
    a1 = predicted_impact_angles(mech, 277)
    a2 = predicted_impact_angles(mech, 554)
    assert np.allclose(a1, a2, atol=1e-9)


def test_sign_changes():
    th = np.linspace(0, 2 * np.pi, 721)[:-1]
    z = sign_changes(th, np.sin(th - 0.3), periodic=True)
    assert np.allclose(z, [0.3, 0.3 + np.pi], atol=1e-4)
    assert np.allclose(sign_changes(th, np.cos(th)), [np.pi / 2, 3 * np.pi / 2], atol=1e-4)
    # a crossing through the wrap only shows up when periodic
    v = np.cos(th + 0.01 * 0) + 0.0
    v = np.where(th < np.pi, 1.0, -1.0)
    assert sign_changes(th, v).size == 1 and sign_changes(th, v, periodic=True).size == 2
    assert sign_changes(th, np.ones_like(th), periodic=True).size == 0
    assert sign_changes(th, np.zeros_like(th), periodic=True).size == 0


def _n_changes(mech, rpm=277):
    return predicted_impact_angles(mech, rpm, n=3600).size


def test_printed_inertias_reproduce_thesis_two_impacts_per_revolution():
    """Thesis Fig. 9: M_A changes sign twice per revolution at 277 rpm without spring (with the printed I3, I4)."""
    mech = default_mechanism(thesis_printed_inertias=True)
    angles = predicted_impact_angles(mech, 277, n=3600)
    assert angles.size == 2
    f = kinetostatics(mech, crank_grid(0.1), W277)
    assert f.moment_A.max() > 0 > f.moment_A.min()


def test_consistent_inertias_give_two_strong_lobes_and_two_weak_ones():
    """Uniform-bar I3: a strong positive and a strong negative lobe, but the positive -> negative transition
    is spread over a band where M_A wobbles around zero: two weak lobes, 4 crossings (docs/model.md)."""
    mech = default_mechanism()
    th = crank_grid(0.1)
    f = kinetostatics(mech, th, W277)
    z = sign_changes(th, f.moment_A, periodic=True)
    assert z.size == 4
    # lobe peaks between consecutive crossings
    edges = np.concatenate((z, [z[0] + 2 * np.pi]))
    peaks = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = ((th - lo) % (2 * np.pi)) < (hi - lo)
        peaks.append(np.abs(f.moment_A[sel]).max())
    peaks = np.sort(peaks)
    assert peaks[1] < 0.2 * peaks[-1]     # two lobes are weak
    assert peaks[2] > 0.5 * peaks[-1]     # two carry the load
    # no physically possible I3 (<= m L^2/4) removes the weak lobe; the printed value does
    assert _n_changes(mech.with_params(I3=mech.m3 * mech.L3**2 / 4)) == 4
    assert _n_changes(mech.with_params(I3=35e-3)) == 2


def test_m_a_does_not_depend_on_follower_or_crank_inertia():
    """M_A follows from the coupler's moment balance about A alone (no spring)."""
    m = default_mechanism(g=G)
    th = crank_grid(1.0)
    a = kinetostatics(m, th, W277).moment_A
    b = kinetostatics(m.with_params(m4=1.0, I4=0.1, m2=3.0, I2=0.1, rg2=0.05), th, W277).moment_A
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12)


def test_mid_link_spring_behaviour():
    """Thesis: the spring at mid-links still lets M_A change sign. Printed inertias: yes at 277 rpm.
    Consistent inertias: only from 415 rpm on (at 277 rpm it keeps M_A negative; docs/model.md)."""
    sp = mid_link_spring()
    assert _n_changes(default_mechanism(thesis_printed_inertias=True).with_params(spring=sp)) >= 2
    uniform = default_mechanism().with_params(spring=sp)
    assert _n_changes(uniform, 277) == 0
    assert _n_changes(uniform, 415) >= 2 and _n_changes(uniform, 554) >= 2


def test_thesis_optimum_spring():
    """Thesis optimum (b3=0.362, b4=0.031, k=279, s0=0.110) keeps M_A negative with consistent inertias at all
    three speeds; with the printed inertias it does not (a positive lobe remains)."""
    mech = default_mechanism().with_params(spring=THESIS_OPTIMUM_SPRING)
    for rpm in (277, 415, 554):
        f = kinetostatics(mech, crank_grid(0.1), rpm_to_rad_s(rpm))
        assert f.moment_A.max() < 0
        assert (f.spring_length > THESIS_OPTIMUM_SPRING.s0).all()  # extension spring stays stretched
    printed = default_mechanism(thesis_printed_inertias=True).with_params(spring=THESIS_OPTIMUM_SPRING)
    assert _n_changes(printed) == 2
