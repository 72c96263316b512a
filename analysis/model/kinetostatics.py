"""Inverse dynamics (kinetostatics) of the rigid four-bar: pin forces and crank torque for a prescribed motion.

Sign convention (as in the thesis' matrix and Norton's textbook): ``R_ij`` is the force exerted BY link i
ON link j (N, global x/y components). The force on link i by link j is therefore ``-R_ij``:

* ``R12``: by the ground on the crank at O,      ``R32``: by the coupler on the crank at A,
* ``R43``: by the follower on the coupler at B,  ``R14``: by the ground on the follower at C,
* ``R34 = -R43``: by the coupler (journal) on the follower (sleeve) at the clearance joint B.

``T2`` is the torque (N·m, counter-clockwise positive) the drive applies to the crank; ``T2 * omega2`` is the
drive power. ``moment_A`` is the thesis' M_A = AB x R34 (z component, N·m).

Newton–Euler for links 2, 3, 4 (docs/model.md, "Kinetostatics"), with g = mech.gravity_vector (default (0, -gravity)), a spring force
Fs = k (s - s0) (B4 - B3)/s acting on the coupler at B3 and -Fs on the follower at B4:

    link 2:  R12 + R32 + m2 g = m2 aG2,          (O-G2) x R12 + (A-G2) x R32 + T2 = I2 alpha2
    link 3: -R32 + R43 + Fs + m3 g = m3 aG3,     (A-G3) x (-R32) + (B-G3) x R43 + (B3-G3) x Fs = I3 alpha3
    link 4: -R43 + R14 - Fs + m4 g = m4 aG4,     (B-G4) x (-R43) + (C-G4) x R14 - (B4-G4) x Fs = I4 alpha4

The default solver (``method="closed"``) eliminates the pin forces in order: moments of link 3 about A and
link 4 about C give a 2x2 system for R43, then R32, R14, R12 and T2 follow from the force and moment balances.
``method="matrix"`` assembles the 9x9 system per angle (moments about the centres of mass) and solves the whole
stack with one batched ``np.linalg.solve`` — an independent check of the closed form.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labrig.errors import ModelError, UsageError

from .kinematics import (Kinematics, crank_grid, joint_positions, kinematics, link_states_cm, point_on_link,
                         rpm_to_rad_s)
from .mechanism import Mechanism, Spring


@dataclass
class Forces:
    """Result of :func:`kinetostatics`; arrays have one row per crank angle.

    Attributes
    ----------
    theta2 : (N,) rad
    R12, R32, R43, R14 : (N,2) N — force BY link i ON link j (see module docstring)
    T2 : (N,) N·m — drive torque on the crank, counter-clockwise positive
    spring_force : (N,2) N — spring force on the coupler at B3 (zeros without spring)
    spring_length : (N,) m — |B3B4| (NaN without spring)
    moment_A : (N,) N·m — M_A = AB x R34 (z component)
    kin : Kinematics
    """

    theta2: np.ndarray
    R12: np.ndarray
    R32: np.ndarray
    R43: np.ndarray
    R14: np.ndarray
    T2: np.ndarray
    spring_force: np.ndarray
    spring_length: np.ndarray
    moment_A: np.ndarray
    kin: Kinematics

    @property
    def R34(self) -> np.ndarray:
        """Force by the coupler (journal) on the follower (sleeve) at B, (N,2) N."""
        return -self.R43


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def spring_state(mech: Mechanism, kin: Kinematics, spring: Spring | None = None):
    """Spring geometry and force for each sample.

    Returns
    -------
    B3, B4 : (N,2) m        attachment points on coupler (b3 from A) and follower (b4 from C)
    force : (N,2) N         force on the coupler at B3 (k (s - s0) towards B4); the follower gets -force at B4
    length : (N,) m         s = |B4 - B3|
    """
    spring = spring if spring is not None else mech.spring
    if spring is None:
        raise UsageError("this mechanism has no spring")
    B3 = point_on_link(mech, kin, 3, spring.b3)[0]
    B4 = point_on_link(mech, kin, 4, spring.b4)[0]
    d = B4 - B3
    s = np.hypot(d[:, 0], d[:, 1])
    if np.any(s < 1e-9):
        raise ModelError("spring attachment points coincide (zero spring length): direction undefined; move b3/b4")
    force = (spring.k * (s - spring.s0) / s)[:, None] * d
    return B3, B4, force, s


def _loads(mech: Mechanism, kin: Kinematics):
    """Geometry and inertia loads shared by both solvers."""
    J = {"A": point_on_link(mech, kin, 2, mech.L2)[0]}
    n = len(kin)
    C = np.broadcast_to(mech.L1 * np.array([np.cos(mech.theta1), np.sin(mech.theta1)]), (n, 2))
    J["C"] = C
    J["B"] = C + mech.L4 * np.stack((np.cos(kin.theta4), np.sin(kin.theta4)), axis=-1)
    cm = link_states_cm(mech, kin)
    g = mech.gravity_vector
    if mech.spring is not None:
        B3, B4, Fs, s = spring_state(mech, kin)
    else:
        B3 = B4 = Fs = np.zeros((n, 2))
        s = np.full(n, np.nan)
    return J, cm, g, B3, B4, Fs, s


def _solve_closed(mech: Mechanism, kin: Kinematics):
    J, cm, g, B3, B4, Fs, s = _loads(mech, kin)
    A, B, C = J["A"], J["B"], J["C"]
    G2, aG2 = cm[2][0], cm[2][2]
    G3, aG3 = cm[3][0], cm[3][2]
    G4, aG4 = cm[4][0], cm[4][2]
    # moments of link 3 about A and link 4 about C:  r3 x R43 = M3,  r4 x R43 = -M4
    M3 = mech.I3 * kin.alpha3 + mech.m3 * _cross(G3 - A, aG3 - g) - _cross(B3 - A, Fs)
    M4 = mech.I4 * kin.alpha4 + mech.m4 * _cross(G4 - C, aG4 - g) + _cross(B4 - C, Fs)
    r3, r4 = B - A, B - C
    det = _cross(r3, r4)
    if np.any(np.abs(det) < 1e-12 * mech.L3 * mech.L4):
        raise ModelError("the coupler and follower are aligned (toggle): pin forces are undefined")
    R43 = (M3[:, None] * r4 + M4[:, None] * r3) / det[:, None]
    R32 = R43 + Fs + mech.m3 * (g - aG3)
    R14 = R43 + Fs + mech.m4 * (aG4 - g)
    R12 = mech.m2 * (aG2 - g) - R32
    T2 = mech.I2 * kin.alpha2 + mech.m2 * _cross(G2, aG2 - g) - _cross(A, R32)
    moment_A = -M3  # = AB x R34 = -(AB x R43)
    return R12, R32, R43, R14, T2, Fs, s, moment_A


def assemble_matrix(mech: Mechanism, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
    """The 9x9 Newton–Euler system per angle, unknowns [R12x, R12y, R32x, R32y, R43x, R43y, R14x, R14y, T2].

    Rows: link 2 (Fx, Fy, M about G2), link 3 (Fx, Fy, M about G3), link 4 (Fx, Fy, M about G4).

    Returns
    -------
    M : (N,9,9), rhs : (N,9)
    """
    J, cm, g, B3, B4, Fs, s = _loads(mech, kin)
    n = len(kin)
    A, B, C = J["A"], J["B"], J["C"]
    O = np.zeros((n, 2))
    G2, aG2 = cm[2][0], cm[2][2]
    G3, aG3 = cm[3][0], cm[3][2]
    G4, aG4 = cm[4][0], cm[4][2]
    M = np.zeros((n, 9, 9))
    rhs = np.zeros((n, 9))

    def moment_cols(row, col, r, sign):
        # sign * (r x F) with F = (x[col], x[col+1]): r_x F_y - r_y F_x
        M[:, row, col] += -sign * r[:, 1]
        M[:, row, col + 1] += sign * r[:, 0]

    # link 2
    M[:, 0, 0] = M[:, 0, 2] = 1.0
    M[:, 1, 1] = M[:, 1, 3] = 1.0
    moment_cols(2, 0, O - G2, 1.0)
    moment_cols(2, 2, A - G2, 1.0)
    M[:, 2, 8] = 1.0
    rhs[:, 0:2] = mech.m2 * (aG2 - g)
    rhs[:, 2] = mech.I2 * kin.alpha2
    # link 3
    M[:, 3, 2], M[:, 3, 4] = -1.0, 1.0
    M[:, 4, 3], M[:, 4, 5] = -1.0, 1.0
    moment_cols(5, 2, A - G3, -1.0)
    moment_cols(5, 4, B - G3, 1.0)
    rhs[:, 3:5] = mech.m3 * (aG3 - g) - Fs
    rhs[:, 5] = mech.I3 * kin.alpha3 - _cross(B3 - G3, Fs)
    # link 4
    M[:, 6, 4], M[:, 6, 6] = -1.0, 1.0
    M[:, 7, 5], M[:, 7, 7] = -1.0, 1.0
    moment_cols(8, 4, B - G4, -1.0)
    moment_cols(8, 6, C - G4, 1.0)
    rhs[:, 6:8] = mech.m4 * (aG4 - g) + Fs
    rhs[:, 8] = mech.I4 * kin.alpha4 + _cross(B4 - G4, Fs)
    return M, rhs


def forces_from_kinematics(mech: Mechanism, kin: Kinematics, method: str = "closed") -> Forces:
    """Kinetostatics for already computed kinematics (see :func:`kinetostatics`)."""
    if method == "closed":
        R12, R32, R43, R14, T2, Fs, s, moment_A = _solve_closed(mech, kin)
    elif method == "matrix":
        M, rhs = assemble_matrix(mech, kin)
        try:
            x = np.linalg.solve(M, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            raise ModelError("singular Newton–Euler matrix (toggle position?)") from None
        R12, R32, R43, R14, T2 = x[:, 0:2], x[:, 2:4], x[:, 4:6], x[:, 6:8], x[:, 8]
        _, _, _, _, _, Fs, s = _loads(mech, kin)
        A = point_on_link(mech, kin, 2, mech.L2)[0]
        B = point_on_link(mech, kin, 4, mech.L4)[0]
        moment_A = _cross(B - A, -R43)
    else:
        raise UsageError(f"method must be 'closed' or 'matrix', not {method!r}")
    return Forces(theta2=kin.theta2, R12=R12, R32=R32, R43=R43, R14=R14, T2=T2, spring_force=Fs,
                  spring_length=s, moment_A=moment_A, kin=kin)


def kinetostatics(mech: Mechanism, theta2, omega2, alpha2=0.0, method: str = "closed") -> Forces:
    """Pin forces and drive torque of the rigid four-bar for a prescribed crank motion.

    Parameters
    ----------
    mech : Mechanism           gravity (mech.gravity) and spring (mech.spring) are included when set
    theta2 : (N,) rad          crank angles
    omega2 : float or (N,)     crank speed, rad/s
    alpha2 : float or (N,)     crank acceleration, rad/s²
    method : "closed" (default, closed-form elimination) or "matrix" (batched 9x9 solve)
    """
    return forces_from_kinematics(mech, kinematics(mech, theta2, omega2, alpha2), method=method)


def sign_changes(theta2, values, periodic: bool = False) -> np.ndarray:
    """Crank angles (rad) where ``values`` changes sign, linearly interpolated between samples.

    With ``periodic=True`` the samples are one revolution and the wrap from the last to the first sample is
    checked too (results in [0, 2 pi)). Exact zeros between samples of opposite sign count once.
    """
    th = np.asarray(theta2, dtype=float).ravel()
    v = np.asarray(values, dtype=float).ravel()
    if th.shape != v.shape:
        raise UsageError("theta2 and values must have the same length")
    if periodic and th.size:
        th = np.append(th, th[0] + 2.0 * np.pi)
        v = np.append(v, v[0])
    nz = np.flatnonzero(v != 0.0)
    if nz.size < 2:
        return np.zeros(0)
    vi, vj = v[nz[:-1]], v[nz[1:]]
    hit = np.flatnonzero(np.sign(vi) != np.sign(vj))
    i, j = nz[hit], nz[hit + 1]
    out = th[i] - v[i] * (th[j] - th[i]) / (v[j] - v[i])
    if periodic:
        out = np.mod(out, 2.0 * np.pi)
        out = np.sort(out)
    return out


def predicted_impact_angles(mech: Mechanism, speed_rpm: float, n: int = 900) -> np.ndarray:
    """Crank angles (rad, sorted, in [0, 2 pi)) where M_A changes sign at constant ``speed_rpm``
    (thesis section 3.3: each sign change of the moment of R34 about A predicts an impact at B)."""
    theta2 = np.arange(int(n)) * (2.0 * np.pi / int(n))
    f = kinetostatics(mech, theta2, rpm_to_rad_s(speed_rpm))
    return sign_changes(theta2, f.moment_A, periodic=True)


__all__ = ["Forces", "kinetostatics", "forces_from_kinematics", "assemble_matrix", "spring_state", "sign_changes",
           "predicted_impact_angles", "crank_grid", "joint_positions"]
