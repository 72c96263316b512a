"""Closed-form kinematics of the rigid four-bar O-A-B-C (vectorised over crank angles).

Conventions (docs/model.md, "Kinematics"): O at the origin, C = L1 (cos theta1, sin theta1), A = O + L2 e2,
B = A + L3 e3 = C + L4 e4 with e_j = (cos theta_j, sin theta_j); angles counter-clockwise from x, in rad;
angular velocities/accelerations counter-clockwise positive (rad/s, rad/s²).

With the perpendicular unit vectors n_j = (-sin theta_j, cos theta_j), differentiating the loop closure gives,
for both velocities (x = omega) and accelerations (x = alpha), the same 2x2 system

    L3 x3 n3 - L4 x4 n4 = R,
    R_vel = -L2 omega2 n2,
    R_acc = -L2 alpha2 n2 + L2 omega2² e2 + L3 omega3² e3 - L4 omega4² e4,

solved by dotting with e4 and e3 (n3·e4 = sin(theta4 - theta3), n4·e3 = -sin(theta4 - theta3)):

    x3 = (R·e4) / (L3 sin(theta4 - theta3)),    x4 = (R·e3) / (L4 sin(theta4 - theta3)).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labrig.errors import ModelError, UsageError

from labrig.rig import ACCEL_SENSOR_DISTANCE_M
from labrig.rig import rpm_to_rad_s  # noqa: F401 - re-exported for the model's users

from .mechanism import Mechanism

#: Relative tolerance on the assembly condition |L3 - L4| <= |AC| <= L3 + L4.
ASSEMBLY_TOL = 1e-12


@dataclass
class Kinematics:
    """Angles (rad), angular velocities (rad/s) and accelerations (rad/s²) of the links, one entry per sample."""

    theta2: np.ndarray
    omega2: np.ndarray
    alpha2: np.ndarray
    theta3: np.ndarray
    theta4: np.ndarray
    omega3: np.ndarray
    omega4: np.ndarray
    alpha3: np.ndarray
    alpha4: np.ndarray

    def __len__(self) -> int:
        return int(np.size(self.theta2))


def _as_angles(theta2) -> np.ndarray:
    th = np.asarray(theta2, dtype=float)
    if th.ndim > 1:
        raise UsageError("theta2 must be a scalar or a 1-D array of crank angles in rad")
    if not np.all(np.isfinite(th)):
        raise UsageError("theta2 contains NaN or infinite crank angles")
    return np.atleast_1d(th)


def _unit(theta: np.ndarray) -> np.ndarray:
    return np.stack((np.cos(theta), np.sin(theta)), axis=-1)


def _perp(theta: np.ndarray) -> np.ndarray:
    return np.stack((-np.sin(theta), np.cos(theta)), axis=-1)


def _ground_pivot(mech: Mechanism) -> np.ndarray:
    return mech.L1 * np.array([np.cos(mech.theta1), np.sin(mech.theta1)])


def solve_position(mech: Mechanism, theta2) -> tuple[np.ndarray, np.ndarray]:
    """Coupler and follower angles for crank angles ``theta2`` (closed form).

    B is the intersection of the circle of radius L4 about C and of radius L3 about A. With d = A - C,
    psi = atan2(d), cos(gamma) = (L4² + |d|² - L3²) / (2 L4 |d|): theta4 = psi - gamma (open) or psi + gamma
    (crossed); theta3 = atan2(B - A). On the open branch sin(theta4 - theta3) > 0.

    Parameters
    ----------
    mech : Mechanism
    theta2 : float or (N,) array, rad

    Returns
    -------
    theta3, theta4 : (N,) arrays, rad in (-pi, pi]

    Raises
    ------
    ModelError
        The linkage cannot be assembled at some crank angle (|AC| outside [|L3 - L4|, L3 + L4]).
    """
    th2 = _as_angles(theta2)
    if mech.branch not in ("open", "crossed"):
        raise UsageError(f"branch must be 'open' or 'crossed', not {mech.branch!r}")
    C = _ground_pivot(mech)
    ax = mech.L2 * np.cos(th2) - C[0]
    ay = mech.L2 * np.sin(th2) - C[1]
    s2 = ax * ax + ay * ay
    s = np.sqrt(s2)
    L3, L4 = mech.L3, mech.L4
    smax, smin = L3 + L4, abs(L3 - L4)
    tol = ASSEMBLY_TOL * smax
    bad = (s > smax + tol) | (s < smin - tol) | (s == 0.0)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ModelError(
            f"the four-bar cannot be assembled at theta2={np.degrees(th2[i]):.2f} deg: |AC|={s[i]:.4g} m outside "
            f"[{smin:.4g}, {smax:.4g}] m; check L1..L4 (Grashof crank-rocker needs the crank shortest)")
    cosg = np.clip((L4 * L4 + s2 - L3 * L3) / (2.0 * L4 * s), -1.0, 1.0)
    gamma = np.arccos(cosg)
    psi = np.arctan2(ay, ax)
    theta4 = psi - gamma if mech.branch == "open" else psi + gamma
    bx = C[0] + L4 * np.cos(theta4) - mech.L2 * np.cos(th2)
    by = C[1] + L4 * np.sin(theta4) - mech.L2 * np.sin(th2)
    theta3 = np.arctan2(by, bx)
    theta4 = np.arctan2(np.sin(theta4), np.cos(theta4))
    return theta3, theta4


def _solve_rates(mech: Mechanism, theta3, theta4, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve L3 x3 n3 - L4 x4 n4 = R (R: (N,2)) for x3, x4."""
    sin43 = np.sin(theta4 - theta3)
    if np.any(np.abs(sin43) < 1e-12):
        raise ModelError("the coupler and follower are aligned (toggle position): velocities are undefined")
    e3 = _unit(theta3)
    e4 = _unit(theta4)
    x3 = np.einsum("ij,ij->i", R, e4) / (mech.L3 * sin43)
    x4 = np.einsum("ij,ij->i", R, e3) / (mech.L4 * sin43)
    return x3, x4


def kinematics(mech: Mechanism, theta2, omega2, alpha2=0.0) -> Kinematics:
    """Full rigid-body kinematics for crank angles ``theta2`` (rad), crank speed ``omega2`` (rad/s)
    and crank acceleration ``alpha2`` (rad/s²); omega2 and alpha2 may be scalars or arrays like theta2.

    The follower angle of the thesis rig at two crank angles (277 rpm):

    >>> from labrig.analysis.model.mechanism import default_mechanism
    >>> kin = kinematics(default_mechanism(), np.radians([0.0, 90.0]), rpm_to_rad_s(277.0))
    >>> np.round(np.degrees(kin.theta4), 2)
    array([ 96.23, 103.63])
    """
    th2 = _as_angles(theta2)
    n = th2.size
    w2 = np.broadcast_to(np.asarray(omega2, dtype=float), (n,)).astype(float)
    a2 = np.broadcast_to(np.asarray(alpha2, dtype=float), (n,)).astype(float)
    th3, th4 = solve_position(mech, th2)
    e2 = _unit(th2)
    n2 = _perp(th2)
    w3, w4 = _solve_rates(mech, th3, th4, -mech.L2 * w2[:, None] * n2)
    R = (-mech.L2 * a2[:, None] * n2 + mech.L2 * (w2**2)[:, None] * e2
         + mech.L3 * (w3**2)[:, None] * _unit(th3) - mech.L4 * (w4**2)[:, None] * _unit(th4))
    a3, a4 = _solve_rates(mech, th3, th4, R)
    return Kinematics(theta2=th2, omega2=w2, alpha2=a2, theta3=th3, theta4=th4,
                      omega3=w3, omega4=w4, alpha3=a3, alpha4=a4)


def joint_positions(mech: Mechanism, theta2) -> dict[str, np.ndarray]:
    """Positions (m) of the joints ``"O", "A", "B", "C"`` as (N,2) arrays (B computed through the follower)."""
    th2 = _as_angles(theta2)
    th3, th4 = solve_position(mech, th2)
    n = th2.size
    C = np.broadcast_to(_ground_pivot(mech), (n, 2)).copy()
    A = mech.L2 * _unit(th2)
    return {"O": np.zeros((n, 2)), "A": A, "B": C + mech.L4 * _unit(th4), "C": C}


def _joint_state(mech: Mechanism, kin: Kinematics, joint: str):
    """Position, velocity, acceleration (each (N,2)) of joint O, A, B or C."""
    n = len(kin)
    zero = np.zeros((n, 2))
    if joint == "O":
        return zero, zero, zero.copy()
    if joint == "C":
        return np.broadcast_to(_ground_pivot(mech), (n, 2)).copy(), zero, zero.copy()
    if joint == "A":
        e2, n2 = _unit(kin.theta2), _perp(kin.theta2)
        w2, a2 = kin.omega2[:, None], kin.alpha2[:, None]
        return mech.L2 * e2, mech.L2 * w2 * n2, mech.L2 * (a2 * n2 - w2**2 * e2)
    if joint == "B":
        C, _, _ = _joint_state(mech, kin, "C")
        e4, n4 = _unit(kin.theta4), _perp(kin.theta4)
        w4, a4 = kin.omega4[:, None], kin.alpha4[:, None]
        return C + mech.L4 * e4, mech.L4 * w4 * n4, mech.L4 * (a4 * n4 - w4**2 * e4)
    raise UsageError(f"unknown joint {joint!r}; use O, A, B or C")


_LINK_BASE = {2: "O", 3: "A", 4: "C"}


def point_on_link(mech: Mechanism, kin: Kinematics, link: int, distance: float, offset: float = 0.0,
                  origin: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (m), velocity (m/s) and acceleration (m/s²) of a point fixed on a link, each (N,2).

    Parameters
    ----------
    link : 2 (crank), 3 (coupler) or 4 (follower)
    distance : float
        Distance (m) along the link line from its first joint (link 2 from O, 3 from A, 4 from C), towards
        the other joint. With ``origin="B"`` (links 3 and 4 only) it is measured from B towards A (link 3)
        or towards C (link 4).
    offset : float
        Perpendicular distance (m), positive to the left of the link direction (first joint -> other joint).
    origin : None or "B"
    """
    if link not in _LINK_BASE:
        raise UsageError(f"link must be 2, 3 or 4, not {link!r}")
    theta = {2: kin.theta2, 3: kin.theta3, 4: kin.theta4}[link]
    omega = {2: kin.omega2, 3: kin.omega3, 4: kin.omega4}[link][:, None]
    alpha = {2: kin.alpha2, 3: kin.alpha3, 4: kin.alpha4}[link][:, None]
    e, nrm = _unit(theta), _perp(theta)
    if origin is None:
        base = _LINK_BASE[link]
        along = float(distance)
    elif origin == "B":
        if link == 2:
            raise UsageError("origin='B' applies to links 3 and 4 only")
        base = "B"
        along = -float(distance)
    else:
        raise UsageError(f"origin must be None or 'B', not {origin!r}")
    p0, v0, a0 = _joint_state(mech, kin, base)
    r = along * e + float(offset) * nrm
    rp = np.stack((-r[:, 1], r[:, 0]), axis=-1)  # z x r
    return p0 + r, v0 + omega * rp, a0 + alpha * rp - omega**2 * r


def follower_point(mech: Mechanism, kin: Kinematics, distance_from_B: float = ACCEL_SENSOR_DISTANCE_M):
    """Point on the follower, ``distance_from_B`` (m) from B towards C (the accelerometer, thesis point D)."""
    return point_on_link(mech, kin, 4, distance_from_B, origin="B")


def link_accelerations_cm(mech: Mechanism, kin: Kinematics) -> dict[int, np.ndarray]:
    """Centre-of-mass accelerations (m/s², (N,2)) of links 2, 3, 4 (keys 2, 3, 4)."""
    return {2: point_on_link(mech, kin, 2, mech.rg2)[2],
            3: point_on_link(mech, kin, 3, mech.rg3)[2],
            4: point_on_link(mech, kin, 4, mech.rg4)[2]}


def link_states_cm(mech: Mechanism, kin: Kinematics) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Centre-of-mass (position, velocity, acceleration) of links 2, 3, 4, each (N,2)."""
    return {2: point_on_link(mech, kin, 2, mech.rg2),
            3: point_on_link(mech, kin, 3, mech.rg3),
            4: point_on_link(mech, kin, 4, mech.rg4)}


#: finest crank grid (deg): 360 000 points per revolution (the CLI tables hold ~20 columns of them)
MIN_STEP_DEG = 1e-3


def crank_grid(step_deg: float = 0.4) -> np.ndarray:
    """Crank angles (rad) over one revolution [0, 2 pi) at ``step_deg`` spacing
    (:data:`MIN_STEP_DEG` <= step <= 90; refused before anything is allocated).

    >>> np.degrees(crank_grid(90.0))
    array([  0.,  90., 180., 270.])
    """
    if not (np.isfinite(step_deg) and MIN_STEP_DEG <= step_deg <= 90):
        raise UsageError(f"step must be {MIN_STEP_DEG:g} .. 90 deg (at most {360 / MIN_STEP_DEG:.0f} crank angles), "
                         f"got {step_deg}")
    n = int(round(360.0 / step_deg))
    return np.arange(n) * (2.0 * np.pi / n)


__all__ = ["Kinematics", "solve_position", "kinematics", "joint_positions", "point_on_link", "follower_point",
           "link_accelerations_cm", "link_states_cm", "rpm_to_rad_s", "crank_grid", "ModelError"]
