"""Rigid four-bar kinematics: loop closure, finite-difference checks of rates, limiting cases."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from labrig.analysis.model.kinematics import (crank_grid, follower_point, joint_positions, kinematics,
                                        link_accelerations_cm, point_on_link, rpm_to_rad_s, solve_position)
from labrig.analysis.model.mechanism import default_mechanism
from labrig.errors import ModelError

W277 = rpm_to_rad_s(277)


def unit(theta):
    return np.stack((np.cos(theta), np.sin(theta)), axis=-1)


def loop_residual(mech, th2, th3, th4):
    C = mech.L1 * np.array([np.cos(mech.theta1), np.sin(mech.theta1)])
    return mech.L2 * unit(th2) + mech.L3 * unit(th3) - C - mech.L4 * unit(th4)


def d_dx(f, x, h):
    """4th-order central difference of f at x."""
    return (-f(x + 2 * h) + 8 * f(x + h) - 8 * f(x - h) + f(x - 2 * h)) / (12 * h)


def d_angle(f, x, h):
    a2, a1, m1, m2 = f(x + 2 * h), f(x + h), f(x - h), f(x - 2 * h)
    wrap = lambda d: np.angle(np.exp(1j * d))  # noqa: E731
    return (-wrap(a2 - m2) + 8 * wrap(a1 - m1)) / (12 * h)


@pytest.mark.parametrize("branch", ["open", "crossed"])
def test_loop_closure_full_revolution(branch):
    mech = default_mechanism(branch=branch)
    th2 = crank_grid(0.1)
    th3, th4 = solve_position(mech, th2)
    assert np.abs(loop_residual(mech, th2, th3, th4)).max() < 1e-12
    s = np.sin(th4 - th3)
    assert (s > 0).all() if branch == "open" else (s < 0).all()
    J = joint_positions(mech, th2)
    assert np.allclose(np.hypot(*(J["B"] - J["A"]).T), mech.L3, atol=1e-12, rtol=0)
    assert np.allclose(np.hypot(*(J["B"] - J["C"]).T), mech.L4, atol=1e-12, rtol=0)


def test_loop_closure_tilted_ground_and_branches_mirror():
    mech = default_mechanism(theta1=0.3)
    th2 = crank_grid(1.0)
    th3, th4 = solve_position(mech, th2)
    assert np.abs(loop_residual(mech, th2, th3, th4)).max() < 1e-12
    # with theta1 = 0 the crossed branch is the mirror image of the open one at the mirrored crank angle
    m0 = default_mechanism()
    o3, o4 = solve_position(m0, th2)
    c3, c4 = solve_position(m0.with_params(branch="crossed"), -th2)
    assert np.allclose(np.angle(np.exp(1j * (o3 + c3))), 0, atol=1e-12)
    assert np.allclose(np.angle(np.exp(1j * (o4 + c4))), 0, atol=1e-12)


def test_cannot_assemble_raises_model_error():
    with pytest.raises(ModelError, match="cannot be assembled"):
        solve_position(default_mechanism(L1=1.0), crank_grid(1.0))


@pytest.mark.parametrize("branch", ["open", "crossed"])
def test_velocities_match_finite_differences_constant_speed(branch):
    mech = default_mechanism(branch=branch)
    th2 = crank_grid(3.0)
    kin = kinematics(mech, th2, W277)
    h = 1e-3
    for i, name in ((0, "omega3"), (1, "omega4")):
        fd = d_angle(lambda x: solve_position(mech, x)[i], th2, h) * W277
        assert np.allclose(getattr(kin, name), fd, rtol=1e-9, atol=1e-9 * W277)
    # accelerations at constant speed: d(omega)/dt = omega2 d(omega)/d(theta2)
    for name in ("omega3", "omega4"):
        fd = d_dx(lambda x: getattr(kinematics(mech, x, W277), name), th2, h) * W277
        alpha = getattr(kin, name.replace("omega", "alpha"))
        assert np.allclose(alpha, fd, rtol=1e-8, atol=1e-8 * W277**2)


def varying_motion(t):
    """Crank motion with strongly varying speed: theta2(t), omega2(t), alpha2(t)."""
    w0, a, nu = W277, 3.0, 7.0
    return w0 * t + a * np.sin(nu * t), w0 + a * nu * np.cos(nu * t), -a * nu**2 * np.sin(nu * t)


def test_rates_match_finite_differences_varying_speed():
    mech = default_mechanism()
    t = np.linspace(0.0, 0.3, 301)
    th2, w2, a2 = varying_motion(t)
    kin = kinematics(mech, th2, w2, a2)
    h = 1e-5

    def kin_at(tt):
        return kinematics(mech, *varying_motion(tt))

    for i, name in ((0, "omega3"), (1, "omega4")):
        fd = d_angle(lambda tt: solve_position(mech, varying_motion(tt)[0])[i], t, h)
        assert np.allclose(getattr(kin, name), fd, rtol=1e-7, atol=1e-7)
    for name in ("omega3", "omega4"):
        fd = d_dx(lambda tt: getattr(kin_at(tt), name), t, h)
        assert np.allclose(getattr(kin, name.replace("omega", "alpha")), fd, rtol=1e-6, atol=1e-4)
    # and the check is able to fail: ignoring alpha2 breaks it
    kin_no_alpha = kinematics(mech, th2, w2, 0.0)
    fd = d_dx(lambda tt: kin_at(tt).omega3, t, h)
    assert not np.allclose(kin_no_alpha.alpha3, fd, rtol=1e-6, atol=1e-4)


@pytest.mark.parametrize("link,dist,offset,origin", [(2, 0.07, 0.01, None), (3, 0.25, -0.02, None),
                                                      (4, 0.1, 0.015, None), (3, 0.05, 0.0, "B"),
                                                      (4, 0.02, 0.0, "B")])
def test_point_velocity_and_acceleration_match_finite_differences(link, dist, offset, origin):
    mech = default_mechanism()
    t = np.linspace(0.0, 0.25, 211)
    h = 1e-5

    def state(tt):
        return point_on_link(mech, kinematics(mech, *varying_motion(tt)), link, dist, offset, origin)

    pos, vel, acc = state(t)
    fd_v = d_dx(lambda tt: state(tt)[0], t, h)
    fd_a = d_dx(lambda tt: state(tt)[1], t, h)
    scale_v, scale_a = np.abs(vel).max(), np.abs(acc).max()
    assert np.abs(vel - fd_v).max() < 1e-8 * scale_v
    assert np.abs(acc - fd_a).max() < 1e-6 * scale_a


def test_points_sit_where_documented():
    mech = default_mechanism()
    th2 = crank_grid(2.0)
    kin = kinematics(mech, th2, W277)
    J = joint_positions(mech, th2)
    assert np.allclose(point_on_link(mech, kin, 2, mech.L2)[0], J["A"], atol=1e-14)
    assert np.allclose(point_on_link(mech, kin, 3, mech.L3)[0], J["B"], atol=1e-12)
    assert np.allclose(point_on_link(mech, kin, 4, mech.L4)[0], J["B"], atol=1e-14)
    assert np.allclose(point_on_link(mech, kin, 3, 0.0, origin="B")[0], J["B"], atol=1e-14)
    p_from_b = point_on_link(mech, kin, 3, 0.1, origin="B")
    p_from_a = point_on_link(mech, kin, 3, mech.L3 - 0.1)
    for x, y in zip(p_from_b, p_from_a):
        assert np.allclose(x, y, atol=1e-9)
    d = follower_point(mech, kin, 0.02)
    e = point_on_link(mech, kin, 4, mech.L4 - 0.02)
    for x, y in zip(d, e):
        assert np.allclose(x, y, atol=1e-9)
    assert np.allclose(np.hypot(*(d[0] - J["B"]).T), 0.02)
    # offset is to the left of the link direction
    left = point_on_link(mech, kin, 4, 0.0, offset=0.01)[0] - J["C"]
    e4 = unit(kin.theta4)
    assert np.allclose(e4[:, 0] * left[:, 1] - e4[:, 1] * left[:, 0], 0.01)
    acm = link_accelerations_cm(mech, kin)
    assert np.allclose(acm[3], point_on_link(mech, kin, 3, mech.L3 / 2)[2])
    assert np.allclose(acm[2], 0.0)  # crank centre of mass on the pivot


def test_parallelogram_special_case():
    # L1 = L3, L2 = L4 (change-point linkage): the parallelogram (coupler parallel to the ground, follower
    # parallel to the crank) is the open branch (sin(theta4 - theta3) > 0) for 0 < theta2 < pi and the crossed
    # one for pi < theta2 < 2 pi; the branches meet at the toggles theta2 = 0, pi.
    up = np.radians(np.array([20.0, 60.0, 100.0, 150.0]))
    kin_open = kinematics(default_mechanism(L1=0.41, L2=0.1, L3=0.41, L4=0.1, branch="open"), up, W277, 12.0)
    kin_cross = kinematics(default_mechanism(L1=0.41, L2=0.1, L3=0.41, L4=0.1, branch="crossed"), up + np.pi,
                           W277, 12.0)
    th2 = np.concatenate((up, up + np.pi))
    kin = type(kin_open)(*(np.concatenate((getattr(kin_open, f), getattr(kin_cross, f)))
                           for f in kin_open.__dataclass_fields__))
    assert np.allclose(np.angle(np.exp(1j * kin.theta3)), 0.0, atol=1e-12)
    assert np.allclose(np.angle(np.exp(1j * (kin.theta4 - th2))), 0.0, atol=1e-12)
    assert np.allclose(kin.omega3, 0.0, atol=1e-9) and np.allclose(kin.omega4, W277)
    assert np.allclose(kin.alpha3, 0.0, atol=1e-7) and np.allclose(kin.alpha4, 12.0)


def test_scaling_all_lengths_leaves_angles_and_rates_unchanged():
    m1 = default_mechanism()
    m2 = default_mechanism(L1=2 * m1.L1, L2=2 * m1.L2, L3=2 * m1.L3, L4=2 * m1.L4)
    th2 = crank_grid(5.0)
    k1, k2 = kinematics(m1, th2, W277, 3.0), kinematics(m2, th2, W277, 3.0)
    for name in ("theta3", "theta4", "omega3", "omega4", "alpha3", "alpha4"):
        assert np.allclose(getattr(k1, name), getattr(k2, name), rtol=1e-12, atol=1e-12)


def test_velocity_linear_in_crank_speed_and_reversal():
    mech = default_mechanism()
    th2 = crank_grid(4.0)
    k1, k2 = kinematics(mech, th2, W277), kinematics(mech, th2, -2 * W277)
    assert np.allclose(k2.omega3, -2 * k1.omega3) and np.allclose(k2.omega4, -2 * k1.omega4)
    assert np.allclose(k2.alpha3, 4 * k1.alpha3) and np.allclose(k2.alpha4, 4 * k1.alpha4)


@settings(max_examples=25, deadline=None)
@given(L2=st.floats(0.05, 0.15), L3=st.floats(0.3, 0.5), L4=st.floats(0.2, 0.35), theta1=st.floats(-1.0, 1.0),
       branch=st.sampled_from(["open", "crossed"]))
def test_random_crank_rockers_close_and_differentiate(L2, L3, L4, theta1, branch):
    L1 = 0.41
    others = sorted((L1, L3, L4))
    # crank-rocker (crank shortest, Grashof) with a margin from the change-point case (toggles blow rates up)
    assume(L2 + others[2] <= others[0] + others[1] - 0.03)
    mech = default_mechanism(L1=L1, L2=L2, L3=L3, L4=L4, theta1=theta1, branch=branch)
    th2 = crank_grid(10.0)
    th3, th4 = solve_position(mech, th2)
    assert np.abs(loop_residual(mech, th2, th3, th4)).max() < 1e-12
    kin = kinematics(mech, th2, 1.0)
    fd = d_angle(lambda x: solve_position(mech, x)[1], th2, 1e-4)
    assert np.allclose(kin.omega4, fd, rtol=1e-6, atol=1e-6)
