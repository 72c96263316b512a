"""Spring placement optimisation (thesis section 3.6, "Spring Parameters Optimization").

Problem: choose the attachment points b3 (from A along AB) and b4 (from C along CB) — optionally also the
stiffness k and free length s0 — of a linear spring between coupler and follower so that the peak drive torque
max|T2| over one revolution at constant crank speed is minimal, subject to the moment M_A = AB x R34 keeping
one sign over the whole revolution with a margin (no contact loss, hence no impact, in the clearance joint B).

Because the kinetostatic equations are linear in the loads, the forces are the no-spring forces plus the
spring's contribution; the kinematics and the no-spring forces are computed once, and the spring contribution
is evaluated for a whole population of candidate springs at once (``differential_evolution(vectorized=True)``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import differential_evolution

from labrig.errors import ModelError, UsageError
from labrig.rig import DEFAULT_SPEED_RPM

from .kinematics import kinematics, rpm_to_rad_s
from .kinetostatics import forces_from_kinematics, sign_changes
from .mechanism import Mechanism, Spring

#: Bounds used when k and s0 are optimised too (N/m, m).
K_BOUNDS_N_M = (10.0, 2000.0)
S0_BOUNDS_M = (0.01, 0.40)


@dataclass
class SpringOptimum:
    """Result of :func:`optimise_spring`.

    Attributes
    ----------
    spring : Spring                 optimum (k, s0 fixed to the input spring's unless optimised)
    max_abs_T2_Nm : float           peak |T2| with the optimum spring, on the optimisation grid (N·m)
    no_spring_max_abs_T2_Nm : float the same without spring (N·m)
    moment_A_min_Nm, moment_A_max_Nm : float   range of M_A with the optimum spring (N·m)
    moment_A_sign : int             +1 or -1: the sign M_A keeps (0 if the optimum is infeasible)
    spring_length_min_m, spring_length_max_m : float   range of the spring length over the cycle (m)
    feasible : bool                 M_A keeps one sign with the margin on the optimisation grid
    margin_Nm : float               required min |M_A| (N·m)
    speed_rpm : float
    n_angles : int
    nfev : int                      number of candidate springs evaluated
    message : str                   optimiser message
    """

    spring: Spring
    max_abs_T2_Nm: float
    no_spring_max_abs_T2_Nm: float
    moment_A_min_Nm: float
    moment_A_max_Nm: float
    moment_A_sign: int
    spring_length_min_m: float
    spring_length_max_m: float
    feasible: bool
    margin_Nm: float
    speed_rpm: float
    n_angles: int
    nfev: int
    message: str


class _SpringModel:
    """Precomputed kinematics and no-spring forces; evaluates the spring contribution for many springs."""

    def __init__(self, mech: Mechanism, speed_rpm: float, n_angles: int):
        if n_angles < 8:
            raise UsageError("n_angles must be at least 8")
        self.mech = mech.with_params(spring=None)
        self.theta2 = np.arange(int(n_angles)) * (2.0 * np.pi / int(n_angles))
        self.kin = kinematics(self.mech, self.theta2, rpm_to_rad_s(speed_rpm))
        base = forces_from_kinematics(self.mech, self.kin)
        self.T2_0 = base.T2
        self.MA_0 = base.moment_A
        k = self.kin
        m = self.mech
        self.e3 = np.stack((np.cos(k.theta3), np.sin(k.theta3)))      # (2,N)
        self.e4 = np.stack((np.cos(k.theta4), np.sin(k.theta4)))
        self.A = m.L2 * np.stack((np.cos(k.theta2), np.sin(k.theta2)))
        self.C = m.L1 * np.array([np.cos(m.theta1), np.sin(m.theta1)])[:, None]
        self.r3 = m.L3 * self.e3
        self.r4 = m.L4 * self.e4
        self.det = self.r3[0] * self.r4[1] - self.r3[1] * self.r4[0]

    def evaluate(self, b3, b4, k, s0):
        """T2, M_A and spring length s, each (P,N), for P springs (arrays of shape (P,))."""
        b3, b4, k, s0 = (np.asarray(v, dtype=float)[:, None, None] for v in (b3, b4, k, s0))
        rB3 = b3 * self.e3[None]                       # B3 - A, (P,2,N)
        rB4 = b4 * self.e4[None]                       # B4 - C
        d = (self.C[None] + rB4) - (self.A[None] + rB3)  # B4 - B3
        s = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)       # (P,N)
        s = np.maximum(s, 1e-12)
        F = (k[:, 0] * (s - s0[:, 0]) / s)[:, None, :] * d
        cross = lambda a, b: a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]  # noqa: E731
        M3 = -cross(rB3, F)
        M4 = cross(rB4, F)
        R43 = (M3[:, None] * self.r4[None] + M4[:, None] * self.r3[None]) / self.det
        R32 = R43 + F
        T2 = self.T2_0[None] - (self.A[0] * R32[:, 1] - self.A[1] * R32[:, 0])
        MA = self.MA_0[None] - M3
        return T2, MA, s


def _one_sign_margin(MA: np.ndarray, sign: int | None) -> tuple[np.ndarray, np.ndarray]:
    """min over the cycle of sign*M_A for the best (or the required) sign; (P,) values and (P,) signs."""
    neg = -MA.max(axis=-1)
    pos = MA.min(axis=-1)
    if sign == -1:
        return neg, -np.ones_like(neg)
    if sign == 1:
        return pos, np.ones_like(pos)
    return np.maximum(neg, pos), np.where(pos >= neg, 1.0, -1.0)


def optimise_spring(mech: Mechanism, speed_rpm: float = DEFAULT_SPEED_RPM, *, optimise_k_s0: bool = False, seed: int = 0,
                    n_angles: int = 360, margin_Nm: float = 0.1, sign: int | None = None, k: float | None = None,
                    s0: float | None = None, maxiter: int = 300, popsize: int = 20, tol: float = 1e-8,
                    penalty: float = 100.0, tension_only: bool = True,
                    tiebreak: float = 1e-4, tiebreak_cap_Nm: float = 1.0) -> SpringOptimum:
    """Optimal spring attachment by ``scipy.optimize.differential_evolution``.

    Objective: max|T2| over one revolution at ``speed_rpm`` (``n_angles`` equally spaced crank angles).
    Constraint: M_A keeps one sign with |M_A| >= ``margin_Nm`` everywhere (``sign=None``: either sign;
    ``-1``: the thesis' M_A <= 0; ``+1``), imposed as an exact penalty ``penalty * violation`` (N·m/N·m).
    The peak torque is flat along b3 -> L3 (a spring from B itself to the follower keeps a constant length:
    it preloads the joint without doing work), so ``tiebreak`` (default 1e-4) subtracts
    ``tiebreak * min(min|M_A|, tiebreak_cap_Nm)``: among (nearly) equal peak torques the one with the larger
    contact margin (up to the cap) wins; the cap stops the bonus from trading peak torque for ever larger preload.
    Variables: 0 < b3 < L3, 0 < b4 < L4; with ``optimise_k_s0`` also k in K_BOUNDS_N_M and s0 in S0_BOUNDS_M.
    With ``tension_only`` (default) the spring must stay stretched (s >= s0) all the revolution: the rig's
    spring is a coil extension spring, which cannot push (the linear law k (s - s0) is only valid for s >= s0).
    k and s0 otherwise come from the arguments, else ``mech.spring``, else the thesis' 279 N/m and 0.110 m.

    Raises
    ------
    ModelError
        No candidate satisfies the constraint (the result would be meaningless).
    """
    if sign not in (None, 1, -1):
        raise UsageError("sign must be None, 1 or -1")
    base = mech.spring or Spring(b3=mech.L3 / 2, b4=mech.L4 / 2)
    k0 = float(k if k is not None else base.k)
    s00 = float(s0 if s0 is not None else base.s0)
    model = _SpringModel(mech, speed_rpm, n_angles)
    eps = 1e-4
    bounds = [(eps * mech.L3, (1 - eps) * mech.L3), (eps * mech.L4, (1 - eps) * mech.L4)]
    if optimise_k_s0:
        bounds += [K_BOUNDS_N_M, S0_BOUNDS_M]
    nfev = 0

    def unpack(x):
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            x = x[:, None]
        if optimise_k_s0:
            return x[0], x[1], x[2], x[3]
        P = x.shape[1]
        return x[0], x[1], np.full(P, k0), np.full(P, s00)

    def objective(x):
        nonlocal nfev
        scalar = np.asarray(x).ndim == 1
        b3, b4, kk, ss = unpack(x)
        nfev += b3.size
        T2, MA, s = model.evaluate(b3, b4, kk, ss)
        val, _ = _one_sign_margin(MA, sign)
        f = np.abs(T2).max(axis=-1) + penalty * np.maximum(0.0, margin_Nm - val) - tiebreak * np.clip(val, 0.0, tiebreak_cap_Nm)
        if tension_only:
            f = f + penalty * np.maximum(0.0, ss - s.min(axis=-1)) / ss
        return float(f[0]) if scalar else f

    res = differential_evolution(objective, bounds, seed=seed, vectorized=True, updating="deferred",
                                 maxiter=maxiter, popsize=popsize, tol=tol, polish=True)
    b3, b4, kk, ss = unpack(res.x)
    T2, MA, s = model.evaluate(b3, b4, kk, ss)
    val, sgn = _one_sign_margin(MA, sign)
    feasible = bool(val[0] >= margin_Nm * (1 - 1e-9)) and (not tension_only or bool(s.min() >= ss[0] * (1 - 1e-9)))
    if not feasible and val[0] <= 0:
        raise ModelError(f"no spring within the bounds keeps M_A one-signed at {speed_rpm} rpm "
                         f"(best min|M_A| {val[0]:.3g} N·m); try optimise_k_s0=True or a smaller margin")
    spring = Spring(b3=float(b3[0]), b4=float(b4[0]), k=float(kk[0]), s0=float(ss[0]))
    return SpringOptimum(spring=spring, max_abs_T2_Nm=float(np.abs(T2).max()),
                         no_spring_max_abs_T2_Nm=float(np.abs(model.T2_0).max()),
                         moment_A_min_Nm=float(MA.min()), moment_A_max_Nm=float(MA.max()),
                         moment_A_sign=int(sgn[0]) if feasible else 0, spring_length_min_m=float(s.min()),
                         spring_length_max_m=float(s.max()), feasible=feasible, margin_Nm=margin_Nm,
                         speed_rpm=float(speed_rpm), n_angles=int(n_angles), nfev=nfev, message=str(res.message))


def evaluate_spring(mech: Mechanism, spring: Spring | None, speed_rpm: float = DEFAULT_SPEED_RPM, n_angles: int = 900) -> dict:
    """Summary of one spring case (``None`` = no spring) at constant speed.

    Returns a dict with ``max_abs_input_torque_Nm``, ``moment_A_min_Nm``, ``moment_A_max_Nm``,
    ``moment_A_sign_changes_deg`` (list) and the spring parameters (or None).
    """
    from .kinetostatics import kinetostatics  # local: avoid a cycle in type checkers

    m = replace(mech, spring=spring)
    th = np.arange(int(n_angles)) * (2.0 * np.pi / int(n_angles))
    f = kinetostatics(m, th, rpm_to_rad_s(speed_rpm))
    return {
        "spring": None if spring is None else {"b3_m": spring.b3, "b4_m": spring.b4, "k_N_m": spring.k,
                                               "s0_m": spring.s0},
        "max_abs_input_torque_Nm": float(np.abs(f.T2).max()),
        "moment_A_min_Nm": float(f.moment_A.min()),
        "moment_A_max_Nm": float(f.moment_A.max()),
        "spring_length_min_m": None if spring is None else float(f.spring_length.min()),
        "spring_length_max_m": None if spring is None else float(f.spring_length.max()),
        "moment_A_sign_changes_deg": [float(v) for v in np.degrees(sign_changes(th, f.moment_A, periodic=True))],
    }


__all__ = ["SpringOptimum", "optimise_spring", "evaluate_spring", "K_BOUNDS_N_M", "S0_BOUNDS_M"]
