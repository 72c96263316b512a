"""Four-bar with a clearance (journal-in-sleeve) joint at B: forward dynamics with contact.

Model (docs/model.md gives the derivation)
--------------------------------------------------
The crank is driven at a prescribed constant speed, theta2(t) = theta2_0 + omega2 t (or, with ``drive=Drive()``,
by a DC motor through the belt with the flywheel; theta2, omega2 are then states). With joint B opened the
coupler (link 3) rotates about the moving pin A and the follower (link 4) about the fixed pivot C: two degrees
of freedom theta3, theta4, equivalent to the journal-centre eccentricity e = B3 - B4 inside the sleeve
(thesis §3.3, eq. 18: contact when |e| > c). Optionally the coupler carries ``n_modes`` pinned-pinned
bending modes q_k in its chord frame (analysis/model/flexible.py), which adds modal coupling to the chord rotation.

    [J_A + Mq sum q²  H^T ] [theta3'']   [ M_A - m3 rg3 e3 x (a_A - g) + e3·(a_A - g) sum_k S_k q_k
    [H               Mq I ] [  q''    ] = [     - 2 omega3 Mq sum_k q_k q_k'                                     ]
                                           [ -S_k n3·(a_A - g) - Mq w_k²(1 - P/P_k) q_k - 2 zeta w_k Mq q_k'
                                             + Mq omega3² q_k + phi_k(b3) n3·F_s                               ]
    J_C theta4'' = M_C

with J_A = I3 + m3 rg3², J_C = I4 + m4 rg4², M_A / M_C the moments of the contact force (applied at the contact
point on the journal / on the sleeve), spring and gravity, S_k = ∫ρA φ_k, H_k = ∫ρA x φ_k, Mq = ρA L3/2.

Contact (analysis/model/contact.py): penetration delta = |e| - c, normal n = e/|e| from the sleeve centre to the
journal centre, delta' = (v_B3 - v_B4)·n; the force on the journal is F = -F_n n + F_t t (t = k x n), with
F_t the regularised Coulomb friction on the slip speed v_t = (v_B3 - v_B4)·t + omega3 R_j - omega4 R_s.
Pin force at A (the rate of the deformed coupler's momentum minus the applied forces):
R_A = m3 a_A + m3 rg3 (alpha3 n3 - omega3² e3) + n3 sum S_k q_k'' - alpha3 e3 sum S_k q_k
- 2 omega3 e3 sum S_k q_k' - omega3² n3 sum S_k q_k - F - F_s - m3 g; it gives the input torque and, with the
drive, the crank row of the (theta3, q, theta2) system (symmetric mass matrix).
Power balance: T2 omega2 + P_axial = dE/dt + P_damping + P_friction + P_modal with
P_damping = (F_n - K delta^n) delta' >= 0, P_friction = -F_t v_t >= 0, P_modal = sum 2 zeta w_k Mq q_k'² >= 0 and
P_axial = P sum (L3/2)(k pi/L3)² q_k q_k' (the axial force on the bar's foreshortening, which the chord geometry
leaves out); the five works are integrated as extra (quadrature) states (N_WORK).

Integrators
-----------
``method="numba"`` (default): numba-compiled Dormand-Prince 5(4) with PI step control, cubic-Hermite dense
output and located contact onsets (secant on the penetration, needed for the impact speed of the hysteresis
laws). ``method`` = any :func:`scipy.integrate.solve_ivp` method ("RK45", "DOP853", "LSODA", "Radau", ...):
reference path on the same compiled right-hand side, contact onsets as terminal events.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from labrig.errors import ModelError, UsageError
from labrig.rig import (DEFAULT_SPEED_RPM, FLYWHEEL_KG_M2, MOTOR_RESISTANCE_OHM, MOTOR_ROTOR_INERTIA_KG_M2,
                        MOTOR_TORQUE_CONSTANT_NM_A, PULLEY_RATIO)

from .contact import ContactLaw, friction_force, hertz_stiffness_eq21, normal_force
from .kinematics import kinematics
from .mechanism import Mechanism

MAX_MODES = 4
FREE, CONTACT, IMPACT = 0, 1, 2
JOURNAL_RADIUS_M = 3.5e-3  # journal diameter 7 mm (thesis §3.3)

# parameter-vector layout ------------------------------------------------------------------------
(P_L1, P_L2, P_L3, P_L4, P_TH1, P_TH20, P_W2, P_M2, P_M3, P_M4, P_J2, P_J4, P_M3RG3, P_M4RG4, P_M2RG2,
 P_G, P_C, P_RJ, P_RS, P_MODEL, P_K, P_N, P_E, P_CMAX, P_DMAX, P_MU, P_VEPS, P_KS, P_S0, P_B3, P_B4,
 P_NM, P_RHOA, P_ZETA, P_EI, P_MQ, P_JA) = range(37)
P_S = 40
P_H = P_S + MAX_MODES
P_WK = P_H + MAX_MODES
P_PK = P_WK + MAX_MODES
P_PHIB3 = P_PK + MAX_MODES
P_DRIVE = P_PHIB3 + MAX_MODES     # 1: crank driven by the DC motor through the belt, 0: prescribed speed
P_JTOT = P_DRIVE + 1              # crank + flywheel + ratio² motor inertia (kg m²)
P_RATIO = P_DRIVE + 2
P_KT = P_DRIVE + 3                # motor torque constant = back-emf constant (N m/A)
P_RES = P_DRIVE + 4               # armature resistance (ohm)
P_VOLT = P_DRIVE + 5              # supply voltage (V)
P_MM = P_DRIVE + 6                # the coupler mass matrix itself, (1+MAX_MODES)², row-major
P_SIZE = P_MM + (1 + MAX_MODES) ** 2

N_AUX = 19
(A_FX, A_FY, A_DELTA, A_DDOT, A_VT, A_FN, A_FT, A_T2, A_PD, A_PF, A_AL3, A_AL4, A_PAX, A_EX, A_EY, A_FEL,
 A_AL2, A_PM, A_PAXW) = range(N_AUX)
#: quadrature states after the mechanical ones (4 + 2 n_modes): crank work, contact damping, friction, modal
#: damping, work of the axial force on the bar's foreshortening (geometric stiffness); the drive's crank angle
#: and speed follow them
N_WORK = 5


@njit(cache=True)
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True)
def _rhs(t, y, p, v0, dy, aux):
    """Right-hand side dy/dt (in place) and auxiliary quantities (aux) at time t, state y.

    v0 < 0 means "not in a located contact episode": the hysteresis laws then use the local rate.
    """
    nm = int(p[P_NM])
    L2 = p[P_L2]
    L3 = p[P_L3]
    L4 = p[P_L4]
    k0 = 4 + 2 * nm
    drive = p[P_DRIVE] > 0.5
    if drive:
        th2 = y[k0 + N_WORK]
        w2 = y[k0 + N_WORK + 1]
    else:
        w2 = p[P_W2]
        th2 = p[P_TH20] + w2 * t
    c2 = math.cos(th2)
    s2 = math.sin(th2)
    rax = L2 * c2
    ray = L2 * s2
    vax = -L2 * w2 * s2
    vay = L2 * w2 * c2
    aax = -L2 * w2 * w2 * c2
    aay = -L2 * w2 * w2 * s2
    th3 = y[0]
    th4 = y[1]
    w3 = y[2]
    w4 = y[3]
    c3 = math.cos(th3)
    s3 = math.sin(th3)
    c4 = math.cos(th4)
    s4 = math.sin(th4)
    rcx = p[P_L1] * math.cos(p[P_TH1])
    rcy = p[P_L1] * math.sin(p[P_TH1])
    # journal (coupler) and sleeve (follower) centres
    bx3 = rax + L3 * c3
    by3 = ray + L3 * s3
    vbx3 = vax - L3 * w3 * s3
    vby3 = vay + L3 * w3 * c3
    bx4 = rcx + L4 * c4
    by4 = rcy + L4 * s4
    vbx4 = -L4 * w4 * s4
    vby4 = L4 * w4 * c4
    ex = bx3 - bx4
    ey = by3 - by4
    r = math.sqrt(ex * ex + ey * ey)
    delta = r - p[P_C]
    fx = 0.0
    fy = 0.0
    fn = 0.0
    fel = 0.0
    ft = 0.0
    ddot = 0.0
    vt = 0.0
    if r > 0.0:
        nx = ex / r
        ny = ey / r
        dvx = vbx3 - vbx4
        dvy = vby3 - vby4
        ddot = dvx * nx + dvy * ny
        vt = -dvx * ny + dvy * nx + w3 * p[P_RJ] - w4 * p[P_RS]
        if delta > 0.0:
            vloc = v0
            if vloc < 0.0:
                vloc = ddot
            fn, fel = normal_force(delta, ddot, int(p[P_MODEL]), p[P_K], p[P_N], p[P_E], p[P_CMAX],
                                   p[P_DMAX], vloc)
            ft = friction_force(fn, vt, p[P_MU], p[P_VEPS])
            fx = -fn * nx - ft * ny
            fy = -fn * ny + ft * nx
    gy = -p[P_G]
    n = 1 + nm
    # modal sums: sum S_k q_k, sum S_k q'_k, Mq sum q_k², Mq sum q_k q'_k, deflection w(b3) at the spring point
    ssq = 0.0
    ssqd = 0.0
    qq = 0.0
    qqd = 0.0
    wb3 = 0.0
    for k in range(nm):
        q = y[4 + k]
        qd = y[4 + nm + k]
        ssq += p[P_S + k] * q
        ssqd += p[P_S + k] * qd
        qq += q * q
        qqd += q * qd
        wb3 += p[P_PHIB3 + k] * q
    qq *= p[P_MQ]
    qqd *= p[P_MQ]
    # spring between coupler point b3 (deflected by w(b3) along n3) and follower point b4 (force on the coupler)
    fsx = 0.0
    fsy = 0.0
    if p[P_KS] > 0.0:
        sx = rcx + p[P_B4] * c4 - (rax + p[P_B3] * c3 - wb3 * s3)
        sy = rcy + p[P_B4] * s4 - (ray + p[P_B3] * s3 + wb3 * c3)
        sl = math.sqrt(sx * sx + sy * sy)
        fs = p[P_KS] * (sl - p[P_S0])
        fsx = fs * sx / sl
        fsy = fs * sy / sl
    m3rg3 = p[P_M3RG3]
    aeffx = aax
    aeffy = aay - gy
    an = -aeffx * s3 + aeffy * c3           # n3·(a_A - g)
    ae3 = aeffx * c3 + aeffy * s3           # e3·(a_A - g)
    # theta3 row (Lagrange, chord frame): moment about A of the applied forces (the spring at its deflected
    # point) - m3 rg3 n3·(a_A - g) + e3·(a_A - g) sum S q - 2 omega3 Mq sum q q'; (J_A + Mq sum q²) on alpha3
    M3 = (_cross(L3 * c3, L3 * s3, fx, fy) + p[P_RJ] * ft
          + _cross(p[P_B3] * c3 - wb3 * s3, p[P_B3] * s3 + wb3 * c3, fsx, fsy)
          - m3rg3 * an + ssq * ae3 - 2.0 * w3 * qqd)
    # moment about C on the follower
    M4 = (-_cross(L4 * c4, L4 * s4, fx, fy) - p[P_RS] * ft - _cross(p[P_B4] * c4, p[P_B4] * s4, fsx, fsy)
          + p[P_M4RG4] * _cross(c4, s4, 0.0, gy))
    al4 = M4 / p[P_J4]
    rhs = np.zeros(n + 1)
    rhs[0] = M3
    paxial = -(fx * c3 + fy * s3)          # compression of the coupler from the force at B
    pmodal = 0.0                           # power dissipated by the modal damping (W)
    paxw = 0.0                             # power of the axial force on the bar's foreshortening (W)
    if nm > 0:
        fs_n = -fsx * s3 + fsy * c3
        mq = p[P_MQ]
        for k in range(nm):
            q = y[4 + k]
            qd = y[4 + nm + k]
            wk = p[P_WK + k]
            cdamp = 2.0 * p[P_ZETA] * wk * mq
            kgeo = mq * wk * wk / p[P_PK + k]      # = (L3/2)(k pi/L3)²: d/dq of the foreshortening ½∫w'² dx
            rhs[1 + k] = (-p[P_S + k] * an - mq * wk * wk * q + kgeo * paxial * q - cdamp * qd
                          + mq * w3 * w3 * q + p[P_PHIB3 + k] * fs_n)
            pmodal += cdamp * qd * qd
            paxw += kgeo * paxial * q * qd
    # coupler mass matrix (theta3, q): constant part + Mq sum q² on theta3
    A = np.zeros((n + 1, n + 1))
    for i in range(n):
        for j in range(n):
            A[i, j] = p[P_MM + i * (1 + MAX_MODES) + j]
    A[0, 0] += qq
    acc = np.zeros(n + 1)
    al2 = 0.0
    # pin force of the crank on the coupler at A without the alpha2, alpha3 and q'' parts: the rate of the
    # coupler's linear momentum m3 v_A + m3 rg3 omega3 n3 + sum S_k (q'_k n3 - q_k omega3 e3) minus the applied
    # forces, i.e. m3 a_A - m3 rg3 omega3² e3 - 2 omega3 e3 sum S q' - omega3² n3 sum S q - F - F_s - m3 g
    rA0x = (p[P_M3] * aax - m3rg3 * w3 * w3 * c3 - 2.0 * w3 * ssqd * c3 + w3 * w3 * ssq * s3 - fx - fsx)
    rA0y = (p[P_M3] * aay - m3rg3 * w3 * w3 * s3 - 2.0 * w3 * ssqd * s3 - w3 * w3 * ssq * c3 - fy - fsy
            - p[P_M3] * gy)
    tdrive = 0.0
    if drive:
        # unknowns (alpha3, q''_k, alpha2): coupler rows get the alpha2 part of a_A = a_A0 + alpha2 L2 n2
        wm = p[P_RATIO] * w2
        tdrive = p[P_RATIO] * p[P_KT] * (p[P_VOLT] - p[P_KT] * wm) / p[P_RES]
        n2n3 = c3 * c2 + s3 * s2            # n2·n3 = e2·e3 = e2 x n3 = cos(th3 - th2)
        n2e3 = -c3 * s2 + s3 * c2           # n2·e3 = e2 x e3 = sin(th3 - th2)
        # symmetric coupling of alpha2 with alpha3 and q'' (kinetic energy cross terms)
        A[0, n] = m3rg3 * L2 * n2n3 - L2 * n2e3 * ssq
        A[n, 0] = A[0, n]
        for k in range(nm):
            A[1 + k, n] = p[P_S + k] * L2 * n2n3
            A[n, 1 + k] = A[1 + k, n]
        A[n, n] = p[P_JTOT] + p[P_M3] * L2 * L2
        rhs[n] = tdrive - _cross(L2 * c2, L2 * s2, rA0x, rA0y) + p[P_M2RG2] * _cross(c2, s2, 0.0, gy)
        _solve_small(A, rhs, acc, n + 1)
        al2 = acc[n]
    else:
        _solve_small(A, rhs, acc, n)
    al3 = acc[0]
    dy[0] = w3
    dy[1] = w4
    dy[2] = al3
    dy[3] = al4
    sq = 0.0
    for k in range(nm):
        dy[4 + k] = y[4 + nm + k]
        dy[4 + nm + k] = acc[1 + k]
        sq += p[P_S + k] * acc[1 + k]
    # full pin force at A (+ m3 alpha2 L2 n2 + alpha3 (m3 rg3 n3 - e3 sum S q) + n3 sum S q'') and the input
    # torque at the crank
    rAx = rA0x + p[P_M3] * al2 * (-L2 * s2) + al3 * (-m3rg3 * s3 - ssq * c3) - sq * s3
    rAy = rA0y + p[P_M3] * al2 * (L2 * c2) + al3 * (m3rg3 * c3 - ssq * s3) + sq * c3
    if drive:
        T2 = tdrive
    else:
        T2 = _cross(L2 * c2, L2 * s2, rAx, rAy) - p[P_M2RG2] * _cross(c2, s2, 0.0, gy)
    pd = (fn - fel) * ddot
    pf = -ft * vt
    dy[k0] = T2 * w2
    dy[k0 + 1] = pd
    dy[k0 + 2] = pf
    dy[k0 + 3] = pmodal
    dy[k0 + 4] = paxw
    if drive:
        dy[k0 + N_WORK] = w2
        dy[k0 + N_WORK + 1] = al2
    aux[A_FX] = fx
    aux[A_FY] = fy
    aux[A_DELTA] = delta
    aux[A_DDOT] = ddot
    aux[A_VT] = vt
    aux[A_FN] = fn
    aux[A_FT] = ft
    aux[A_T2] = T2
    aux[A_PD] = pd
    aux[A_PF] = pf
    aux[A_AL3] = al3
    aux[A_AL4] = al4
    aux[A_PAX] = paxial
    aux[A_EX] = ex
    aux[A_EY] = ey
    aux[A_FEL] = fel
    aux[A_AL2] = al2
    aux[A_PM] = pmodal
    aux[A_PAXW] = paxw


@njit(cache=True)
def _solve_small(A, b, x, n):
    """Solve A x = b (n <= 6) by Gaussian elimination with partial pivoting; A and b are overwritten."""
    for k in range(n):
        piv = k
        for i in range(k + 1, n):
            if abs(A[i, k]) > abs(A[piv, k]):
                piv = i
        if piv != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[piv, j]
                A[piv, j] = tmp
            tmp = b[k]
            b[k] = b[piv]
            b[piv] = tmp
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k, n):
                A[i, j] -= f * A[k, j]
            b[i] -= f * b[k]
    for i in range(n - 1, -1, -1):
        sacc = b[i]
        for j in range(i + 1, n):
            sacc -= A[i, j] * x[j]
        x[i] = sacc / A[i, i]


@njit(cache=True)
def _penetration(t, y, p):
    L2 = p[P_L2]
    if p[P_DRIVE] > 0.5:
        th2 = y[4 + 2 * int(p[P_NM]) + N_WORK]
    else:
        th2 = p[P_TH20] + p[P_W2] * t
    ex = L2 * math.cos(th2) + p[P_L3] * math.cos(y[0]) - p[P_L1] * math.cos(p[P_TH1]) - p[P_L4] * math.cos(y[1])
    ey = L2 * math.sin(th2) + p[P_L3] * math.sin(y[0]) - p[P_L1] * math.sin(p[P_TH1]) - p[P_L4] * math.sin(y[1])
    return math.sqrt(ex * ex + ey * ey) - p[P_C]


@njit(cache=True)
def _hermite(y0, f0, y1, f1, h, s, out):
    s2 = s * s
    s3 = s2 * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    for i in range(y0.size):
        out[i] = h00 * y0[i] + h10 * h * f0[i] + h01 * y1[i] + h11 * h * f1[i]


# Dormand-Prince 5(4) tableau
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_A = np.array([
    [0, 0, 0, 0, 0, 0],
    [1 / 5, 0, 0, 0, 0, 0],
    [3 / 40, 9 / 40, 0, 0, 0, 0],
    [44 / 45, -56 / 15, 32 / 9, 0, 0, 0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0],
    [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]])
_B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0])
_E = np.array([71 / 57600, 0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])


@njit(cache=True)
def _integrate(p, y0, t0, t_end, t_out, rtol, atol, n_ctrl, h0, hmax, pen_tol, max_steps, A, B, E, C,
               max_events):
    ny = y0.size
    n_out = t_out.size
    Y = np.empty((n_out, ny))
    V0 = np.empty(n_out)
    ev_t = np.empty(max_events)
    ev_v = np.empty(max_events)
    ev_peak = np.zeros(max_events)
    ev_tpeak = np.zeros(max_events)
    ev_end = np.full(max_events, np.nan)
    ev_phi = np.zeros(max_events)
    ev_phi_end = np.full(max_events, np.nan)
    n_ev = 0
    K = np.empty((7, ny))
    aux = np.empty(N_AUX)
    y = y0.copy()
    t = t0
    ynew = np.empty(ny)
    ytmp = np.empty(ny)
    yint = np.empty(ny)
    fdum = np.empty(ny)
    d0 = _penetration(t, y, p)
    in_contact = d0 > 0.0
    v0 = -1.0
    f = np.empty(ny)
    _rhs(t, y, p, -1.0, f, aux)
    if in_contact:
        v0 = max(aux[A_DDOT], 1e-3)
        _rhs(t, y, p, v0, f, aux)
    j = 0
    while j < n_out and t_out[j] <= t0:
        Y[j] = y
        V0[j] = v0
        j += 1
    h = h0
    n_steps = 0
    n_rej = 0
    err_old = 1e-4
    locating = 0
    status = 0
    while t < t_end:
        if n_steps + n_rej > max_steps:
            status = 1
            break
        if h > hmax:
            h = hmax
        if t + h > t_end:
            h = t_end - t
        vuse = v0 if in_contact else -1.0
        for i in range(ny):
            K[0, i] = f[i]
        for s in range(1, 7):
            for i in range(ny):
                acc = y[i]
                for r in range(s):
                    acc += h * A[s, r] * K[r, i]
                ytmp[i] = acc
            _rhs(t + C[s] * h, ytmp, p, vuse, fdum, aux)
            for i in range(ny):
                K[s, i] = fdum[i]
        # ynew = ytmp (stage 7 is the 5th-order solution, FSAL)
        for i in range(ny):
            ynew[i] = ytmp[i]
        err = 0.0
        for i in range(n_ctrl):
            e = 0.0
            for s in range(7):
                e += E[s] * K[s, i]
            sc = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
            err += (h * e / sc) ** 2
        err = math.sqrt(err / n_ctrl)
        if err <= 1.0 or h < 1e-12:
            dnew = _penetration(t + h, ynew, p)
            if (not in_contact) and dnew > pen_tol and locating < 30 and h > 1e-12:
                dold = _penetration(t, y, p)
                frac = -dold / (dnew - dold)
                h = h * min(max(frac * 1.0005 + 1e-6, 1e-4), 0.9)
                locating += 1
                n_rej += 1
                continue
            locating = 0
            tnew = t + h
            fnew = np.empty(ny)
            for i in range(ny):
                fnew[i] = K[6, i]
            if (not in_contact) and dnew > 0.0:
                in_contact = True
                _rhs(tnew, ynew, p, -1.0, fnew, aux)
                v0 = max(aux[A_DDOT], 1e-3)
                _rhs(tnew, ynew, p, v0, fnew, aux)
                if n_ev < max_events:
                    ev_t[n_ev] = tnew
                    ev_v[n_ev] = aux[A_DDOT]
                    ev_phi[n_ev] = math.atan2(aux[A_EY], aux[A_EX])
                    n_ev += 1
            elif in_contact:
                # peak force within the step: end point and three interior Hermite points
                for q in range(4):
                    sfr = 0.25 * (q + 1)
                    if q < 3:
                        _hermite(y, f, ynew, fnew, h, sfr, yint)
                    else:
                        for i in range(ny):
                            yint[i] = ynew[i]
                    _rhs(t + sfr * h, yint, p, v0, fdum, aux)
                    if n_ev > 0 and aux[A_FN] > ev_peak[n_ev - 1]:
                        ev_peak[n_ev - 1] = aux[A_FN]
                        ev_tpeak[n_ev - 1] = t + sfr * h
                if dnew <= 0.0:
                    in_contact = False
                    v0 = -1.0
                    _rhs(tnew, ynew, p, -1.0, fnew, aux)
                    if n_ev > 0:
                        ev_end[n_ev - 1] = tnew
                        ev_phi_end[n_ev - 1] = math.atan2(aux[A_EY], aux[A_EX])
            # dense output
            while j < n_out and t_out[j] <= tnew:
                sfr = (t_out[j] - t) / h
                _hermite(y, f, ynew, fnew, h, sfr, yint)
                for i in range(ny):
                    Y[j, i] = yint[i]
                V0[j] = v0 if (in_contact and t_out[j] >= ev_t[max(n_ev - 1, 0)]) else -1.0
                j += 1
            t = tnew
            for i in range(ny):
                y[i] = ynew[i]
                f[i] = fnew[i]
            n_steps += 1
            # PI controller
            errc = max(err, 1e-10)
            fac = 0.9 * errc ** (-0.7 / 5.0) * err_old ** (0.4 / 5.0)
            fac = min(max(fac, 0.2), 5.0)
            err_old = errc
            h = h * fac
        else:
            n_rej += 1
            fac = max(0.9 * err ** (-0.2), 0.1)
            h = h * fac
    while j < n_out:
        Y[j] = y
        V0[j] = v0
        j += 1
    return (Y, V0, n_steps, n_rej, ev_t[:n_ev], ev_v[:n_ev], ev_peak[:n_ev], ev_tpeak[:n_ev], ev_end[:n_ev],
            ev_phi[:n_ev], ev_phi_end[:n_ev], status)


@njit(cache=True)
def _postprocess(T, Y, V0, p):
    n = T.size
    out = np.empty((n, N_AUX))
    dy = np.empty(Y.shape[1])
    aux = np.empty(N_AUX)
    for i in range(n):
        _rhs(T[i], Y[i], p, V0[i], dy, aux)
        out[i] = aux
    return out


# --------------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClearanceJoint:
    """Joint B: journal (on the coupler) of radius ``journal_radius_m`` in a sleeve (on the follower).

    ``clearance_m`` is the radial clearance c = sleeve radius - journal radius (thesis "1 mm" = 0.5 mm radial).
    Materials default to steel (E = 207 GPa, ν = 0.29). ``law.stiffness=None`` -> thesis eq. 21.
    """

    clearance_m: float = 0.5e-3
    journal_radius_m: float = JOURNAL_RADIUS_M
    law: ContactLaw = field(default_factory=ContactLaw)
    youngs_modulus_Pa: float = 207e9
    poisson: float = 0.29

    @property
    def sleeve_radius_m(self) -> float:
        return self.journal_radius_m + self.clearance_m

    def stiffness(self) -> float:
        """Contact stiffness K (N/m^n)."""
        if self.law.stiffness is not None:
            return float(self.law.stiffness)
        return hertz_stiffness_eq21(self.journal_radius_m, self.sleeve_radius_m, self.youngs_modulus_Pa,
                                    self.youngs_modulus_Pa, self.poisson, self.poisson)


@dataclass(frozen=True)
class Drive:
    """DC motor driving the crank through the belt (thesis §3.5: 500 W, 24 V, 2700 rpm permanent-magnet motor,
    pulley ratio 3, flywheel 0.026 kg·m² on the crank shaft).

    Motor torque T_m = k_t (V - k_t ω_m)/R with ω_m = ratio ω2; the crank receives ratio·T_m. The default
    k_t = 24 V / 2700 rpm; R and the rotor inertia are assumptions (not in the thesis). ``voltage_V=None``
    sets V = k_t·ratio·ω_target (no-load speed = target; the mean load only makes the speed droop slightly).
    """

    flywheel_kg_m2: float = FLYWHEEL_KG_M2
    pulley_ratio: float = PULLEY_RATIO
    motor_inertia_kg_m2: float = MOTOR_ROTOR_INERTIA_KG_M2
    torque_constant_Nm_A: float = MOTOR_TORQUE_CONSTANT_NM_A
    resistance_ohm: float = MOTOR_RESISTANCE_OHM
    voltage_V: float | None = None

    def supply_voltage(self, speed_rpm: float) -> float:
        if self.voltage_V is not None:
            return float(self.voltage_V)
        return self.torque_constant_Nm_A * self.pulley_ratio * speed_rpm * 2 * math.pi / 60.0


@dataclass
class ClearanceResult:
    """Time histories of a clearance-joint simulation (one row per output time).

    Forces are those acting on the journal (coupler) from the sleeve, in the ground frame (N).
    ``phase``: 0 free flight, 1 contact, 2 impact (compression phase of a contact episode that started with an
    approach speed above ``impact_speed_m_s``). ``journal_xy_m`` is the eccentricity B3 - B4 (ground frame);
    ``journal_xy_follower_m`` the same in the follower (sleeve) frame (x along C->B).
    """

    t_s: np.ndarray
    theta2: np.ndarray
    theta3: np.ndarray
    theta4: np.ndarray
    omega2: np.ndarray
    omega3: np.ndarray
    omega4: np.ndarray
    alpha3: np.ndarray
    alpha4: np.ndarray
    alpha2: np.ndarray
    journal_xy_m: np.ndarray
    journal_xy_follower_m: np.ndarray
    penetration_m: np.ndarray
    penetration_rate_m_s: np.ndarray
    slip_speed_m_s: np.ndarray
    contact_force_N: np.ndarray
    normal_force_N: np.ndarray
    friction_force_N: np.ndarray
    phase: np.ndarray
    input_torque_Nm: np.ndarray
    axial_compression_N: np.ndarray
    modal_q: np.ndarray
    modal_qdot: np.ndarray
    work_crank_J: np.ndarray
    dissipated_damping_J: np.ndarray
    dissipated_friction_J: np.ndarray
    dissipated_modal_J: np.ndarray
    work_axial_J: np.ndarray
    energy_J: np.ndarray
    onset_t_s: np.ndarray
    onset_speed_m_s: np.ndarray
    onset_peak_force_N: np.ndarray
    onset_peak_t_s: np.ndarray
    onset_end_t_s: np.ndarray
    onset_direction_rad: np.ndarray
    end_direction_rad: np.ndarray
    mech: Mechanism
    joint: ClearanceJoint
    stats: dict

    @property
    def energy_residual_J(self) -> np.ndarray:
        """Energy bookkeeping residual (J) at every output time: crank work + work of the axial force on the
        bar's foreshortening - change of mechanical energy - the three dissipations (contact damping, friction,
        modal damping). Zero up to the integration error."""
        return (self.work_crank_J + self.work_axial_J - (self.energy_J - self.energy_J[0])
                - self.dissipated_damping_J - self.dissipated_friction_J - self.dissipated_modal_J)

    @property
    def dissipated_J(self) -> np.ndarray:
        """Total dissipated energy (J): contact damping + friction + modal damping."""
        return self.dissipated_damping_J + self.dissipated_friction_J + self.dissipated_modal_J

    @property
    def energy_residual_fraction(self) -> float:
        """Largest |energy residual| over the run as a fraction of the total dissipation at its end (-)."""
        d = float(self.dissipated_J[-1])
        r = float(np.max(np.abs(self.energy_residual_J)))
        return r / d if d > 0 else (0.0 if r == 0 else math.inf)

    def follower_point_acceleration(self, distance_from_B: float = 0.020) -> np.ndarray:
        """Acceleration (N,2) in m/s² (ground frame) of the follower point at ``distance_from_B`` toward C."""
        r = self.mech.L4 - distance_from_B
        e4 = np.stack((np.cos(self.theta4), np.sin(self.theta4)), axis=1)
        n4 = np.stack((-np.sin(self.theta4), np.cos(self.theta4)), axis=1)
        return r * (self.alpha4[:, None] * n4 - (self.omega4**2)[:, None] * e4)

    def follower_sensor_acceleration(self, distance_from_B: float = 0.020) -> np.ndarray:
        """Acceleration along the sensor axis n4 = (-sin θ4, cos θ4) (perpendicular to the follower, positive
        toward increasing θ4, i.e. counter-clockwise), m/s²: α4 (L4 - d)."""
        return self.alpha4 * (self.mech.L4 - distance_from_B)


def build_parameters(mech: Mechanism, joint: ClearanceJoint, speed_rpm: float, theta2_0: float = 0.0,
                     n_modes: int = 0, drive: "Drive | None" = None) -> np.ndarray:
    """Pack the model into the float vector used by the compiled kernels."""
    from .flexible import beam_modes

    p = np.zeros(P_SIZE)
    p[P_L1], p[P_L2], p[P_L3], p[P_L4], p[P_TH1] = mech.L1, mech.L2, mech.L3, mech.L4, mech.theta1
    p[P_TH20] = theta2_0
    p[P_W2] = speed_rpm * 2 * math.pi / 60.0
    p[P_M2], p[P_M3], p[P_M4] = mech.m2, mech.m3, mech.m4
    p[P_J2] = mech.I2 + mech.m2 * mech.rg2**2
    p[P_J4] = mech.I4 + mech.m4 * mech.rg4**2
    p[P_M3RG3], p[P_M4RG4], p[P_M2RG2] = mech.m3 * mech.rg3, mech.m4 * mech.rg4, mech.m2 * mech.rg2
    p[P_G] = mech.gravity
    if joint.clearance_m <= 0:
        raise UsageError("the clearance simulation needs clearance_m > 0; use the kinetostatics for the ideal joint")
    p[P_C] = joint.clearance_m
    p[P_RJ] = joint.journal_radius_m
    p[P_RS] = joint.sleeve_radius_m
    law = joint.law
    p[P_MODEL] = law.model_id
    p[P_K] = joint.stiffness()
    p[P_N] = law.exponent
    p[P_E] = law.restitution
    p[P_CMAX] = law.c_max
    p[P_DMAX] = law.d_max
    p[P_MU] = law.friction
    p[P_VEPS] = law.friction_velocity
    if mech.spring is not None:
        p[P_KS], p[P_S0], p[P_B3], p[P_B4] = mech.spring.k, mech.spring.s0, mech.spring.b3, mech.spring.b4
    JA = mech.I3 + mech.m3 * mech.rg3**2
    p[P_JA] = JA
    if not 0 <= n_modes <= MAX_MODES:
        raise UsageError(f"n_modes must be 0..{MAX_MODES}")
    p[P_NM] = n_modes
    M = np.zeros((1 + n_modes, 1 + n_modes))
    M[0, 0] = JA
    if n_modes > 0:
        if mech.coupler is None:
            raise UsageError("a flexible coupler needs mech.coupler (use default_mechanism(coupler=...))")
        bm = beam_modes(mech.coupler, mech.L3, n_modes)
        p[P_RHOA], p[P_ZETA], p[P_EI], p[P_MQ] = bm.rho_A, mech.coupler.damping_ratio, bm.EI, bm.modal_mass
        for k in range(n_modes):
            p[P_S + k] = bm.S[k]
            p[P_H + k] = bm.H[k]
            p[P_WK + k] = bm.omega_rad_s[k]
            p[P_PK + k] = bm.euler_load_N[k]
            p[P_PHIB3 + k] = math.sin((k + 1) * math.pi * (p[P_B3] / mech.L3)) if mech.spring else 0.0
            M[0, 1 + k] = M[1 + k, 0] = bm.H[k]
            M[1 + k, 1 + k] = bm.modal_mass
        if np.linalg.eigvalsh(M).min() <= 0:
            raise ModelError("coupler mass matrix not positive definite: I3/m3 inconsistent with a uniform beam")
    for i in range(1 + n_modes):
        for j in range(1 + n_modes):
            p[P_MM + i * (1 + MAX_MODES) + j] = M[i, j]
    if drive is not None:
        p[P_DRIVE] = 1.0
        p[P_JTOT] = p[P_J2] + drive.flywheel_kg_m2 + drive.pulley_ratio**2 * drive.motor_inertia_kg_m2
        p[P_RATIO] = drive.pulley_ratio
        p[P_KT] = drive.torque_constant_Nm_A
        p[P_RES] = drive.resistance_ohm
        p[P_VOLT] = drive.supply_voltage(speed_rpm)
    return p


def rigid_initial_state(mech: Mechanism, speed_rpm: float, theta2_0: float = 0.0, n_modes: int = 0,
                        drive: bool = False) -> np.ndarray:
    """State with the journal centred (ideal-joint kinematics at theta2_0), modes at rest, works zero; with a
    drive the crank angle and speed are appended (theta2_0, nominal speed)."""
    w2 = speed_rpm * 2 * math.pi / 60.0
    kin = kinematics(mech, theta2_0, w2)
    y = np.zeros(4 + 2 * n_modes + N_WORK + (2 if drive else 0))
    y[:4] = kin.theta3[0], kin.theta4[0], kin.omega3[0], kin.omega4[0]
    if drive:
        y[-2:] = theta2_0, w2
    return y


def _mechanical_energy(mech, p, T, Y, n_modes):
    if p[P_DRIVE] > 0.5:
        th2, w2 = Y[:, 4 + 2 * n_modes + N_WORK], Y[:, 4 + 2 * n_modes + N_WORK + 1]
        j_crank = p[P_JTOT]
    else:
        w2 = p[P_W2]
        th2 = p[P_TH20] + w2 * T
        j_crank = p[P_J2]
    L2 = mech.L2
    th3, th4, w3, w4 = Y[:, 0], Y[:, 1], Y[:, 2], Y[:, 3]
    vA = L2 * w2 * np.stack((-np.sin(th2), np.cos(th2)), axis=1) if np.ndim(w2) == 0 else \
        L2 * w2[:, None] * np.stack((-np.sin(th2), np.cos(th2)), axis=1)
    n3 = np.stack((-np.sin(th3), np.cos(th3)), axis=1)
    e3 = np.stack((np.cos(th3), np.sin(th3)), axis=1)
    vA_n3 = np.einsum("ij,ij->i", vA, n3)
    ke = 0.5 * j_crank * w2**2 + 0.5 * mech.m3 * np.einsum("ij,ij->i", vA, vA) + mech.m3 * mech.rg3 * w3 * vA_n3
    ke += 0.5 * p[P_JA] * w3**2 + 0.5 * p[P_J4] * w4**2
    pe = np.zeros_like(T)
    for k in range(n_modes):
        q, qd = Y[:, 4 + k], Y[:, 4 + n_modes + k]
        vA_e3 = np.einsum("ij,ij->i", vA, e3)
        ke += (0.5 * p[P_MQ] * qd**2 + w3 * p[P_H + k] * qd + vA_n3 * p[P_S + k] * qd
               - w3 * vA_e3 * p[P_S + k] * q + 0.5 * w3**2 * p[P_MQ] * q**2)
        pe += 0.5 * p[P_MQ] * p[P_WK + k] ** 2 * q**2 + mech.gravity * np.cos(th3) * p[P_S + k] * q
    g = mech.gravity
    if g:
        yA = L2 * np.sin(th2)
        pe += g * (mech.m2 * mech.rg2 * np.sin(th2) + mech.m3 * (yA + mech.rg3 * np.sin(th3))
                   + mech.m4 * mech.rg4 * np.sin(th4))
    if mech.spring is not None:
        sp = mech.spring
        rC = mech.L1 * np.array([np.cos(mech.theta1), np.sin(mech.theta1)])
        rA = L2 * np.stack((np.cos(th2), np.sin(th2)), axis=1)
        wb3 = sum(p[P_PHIB3 + k] * Y[:, 4 + k] for k in range(n_modes)) if n_modes else 0.0
        d = rC + sp.b4 * np.stack((np.cos(th4), np.sin(th4)), axis=1) - rA - sp.b3 * e3 - np.multiply(wb3, n3.T).T
        pe += 0.5 * sp.k * (np.linalg.norm(d, axis=1) - sp.s0) ** 2
    return ke, pe


def simulate(mech: Mechanism, joint: ClearanceJoint, speed_rpm: float = DEFAULT_SPEED_RPM, duration_s: float = 1.0, *,
             theta2_0: float = 0.0, y0: np.ndarray | None = None, t_out: np.ndarray | None = None,
             dt_out: float = 0.244e-3 / 4, method: str = "numba", rtol: float = 1e-7,
             atol_angle: float = 1e-10, atol_rate: float = 1e-6, atol_work: float = 1e-7, n_modes: int = 0, hmax: float = 2e-4,
             pen_tol: float = 1e-9, impact_speed_m_s: float = 0.01, max_steps: int = 20_000_000,
             max_events: int = 200_000, drive: Drive | None = None) -> ClearanceResult:
    """Simulate the clearance-joint four-bar for ``duration_s`` at constant crank speed ``speed_rpm``.

    Parameters
    ----------
    mech, joint : mechanism and clearance joint
    t_out : output times (s, sorted, within [0, duration_s]); default a ``dt_out`` grid
    method : "numba" (compiled DOPRI5) or a solve_ivp method name (reference path)
    rtol, atol_angle (rad), atol_rate (rad/s), atol_work (J) : local error tolerances (modal states:
        atol_angle·L3, atol_rate·L3; atol_work for the crank work and the two dissipations)
    n_modes : pinned-pinned bending modes of the coupler (0 = rigid coupler)
    drive : None -> crank at constant ``speed_rpm``; a :class:`Drive` -> DC motor + flywheel + belt, the crank
        angle and speed become states (starting at the nominal speed) and ``input_torque_Nm`` is the drive
        torque at the crank
    pen_tol : tolerance (m) on the penetration at a located contact onset
    """
    if speed_rpm <= 0 or duration_s <= 0:
        raise UsageError("speed_rpm and duration_s must be positive")
    p = build_parameters(mech, joint, speed_rpm, theta2_0, n_modes, drive)
    if y0 is None:
        y0 = rigid_initial_state(mech, speed_rpm, theta2_0, n_modes, drive is not None)
    y0 = np.asarray(y0, float).copy()
    if t_out is None:
        t_out = np.arange(0.0, duration_s + 0.5 * dt_out, dt_out)
        t_out = t_out[t_out <= duration_s]
    t_out = np.ascontiguousarray(t_out, dtype=float)
    n_ctrl = y0.size                      # all states, incl. the three works and the crank, are error-controlled
    atol = np.empty(n_ctrl)
    atol[:2] = atol_angle
    atol[2:4] = atol_rate
    atol[4:4 + n_modes] = atol_angle * mech.L3
    atol[4 + n_modes:4 + 2 * n_modes] = atol_rate * mech.L3
    atol[4 + 2 * n_modes:4 + 2 * n_modes + N_WORK] = atol_work
    if drive is not None:
        atol[-2] = atol_angle
        atol[-1] = atol_rate
    t_wall = time.perf_counter()
    if method == "numba":
        Y, V0, n_steps, n_rej, ev_t, ev_v, ev_pk, ev_tpk, ev_end, ev_phi, ev_phi_end, status = _integrate(
            p, y0, 0.0, float(duration_s), t_out, rtol, atol, n_ctrl, 1e-6, hmax, pen_tol, max_steps,
            _A, _B, _E, _C, max_events)
        if status:
            raise ModelError(f"clearance integration exceeded max_steps={max_steps}; loosen tolerances")
        stats = {"method": "numba-dopri5", "n_steps": int(n_steps), "n_rejected": int(n_rej)}
    else:
        Y, V0, ev_t, ev_v, ev_pk, ev_tpk, ev_end, ev_phi, ev_phi_end, stats = _solve_ivp_path(
            p, y0, float(duration_s), t_out, method, rtol, atol, n_ctrl, hmax)
    stats["wall_s"] = time.perf_counter() - t_wall
    return _assemble(mech, joint, p, t_out, Y, V0, n_modes, ev_t, ev_v, ev_pk, ev_tpk, ev_end, ev_phi,
                     ev_phi_end, stats, impact_speed_m_s)


def _solve_ivp_path(p, y0, t_end, t_out, method, rtol, atol, n_ctrl, hmax):
    from scipy.integrate import solve_ivp

    ny = y0.size
    aux = np.empty(N_AUX)
    state = {"v0": -1.0}
    nfev = 0

    def fun(t, y):
        dy = np.empty(ny)
        _rhs(t, y, p, state["v0"], dy, aux)
        return dy

    def onset(t, y):
        return _penetration(t, y, p)

    onset.terminal = True
    onset.direction = 1.0

    def exit_(t, y):
        return _penetration(t, y, p)

    exit_.terminal = True
    exit_.direction = -1.0

    atol_full = np.concatenate([atol, np.full(ny - n_ctrl, 1e30)])
    Y = np.empty((t_out.size, ny))
    V0 = np.full(t_out.size, -1.0)
    ev_t, ev_v, ev_pk, ev_tpk, ev_end, ev_phi, ev_phi_end = [], [], [], [], [], [], []
    t = 0.0
    y = y0.copy()
    in_contact = _penetration(t, y, p) > 0
    if in_contact:
        dy = np.empty(ny)
        _rhs(t, y, p, -1.0, dy, aux)
        state["v0"] = max(aux[A_DDOT], 1e-3)
    n_seg = 0
    while t < t_end:
        ev = [exit_] if in_contact else [onset]
        mask = (t_out >= t) & (t_out <= t_end)
        sol = solve_ivp(fun, (t, t_end), y, method=method, rtol=rtol, atol=atol_full, events=ev,
                        dense_output=True, max_step=hmax)
        nfev += sol.nfev
        n_seg += 1
        t_stop = sol.t[-1]
        sel = mask & (t_out <= t_stop)
        if sel.any():
            Y[sel] = sol.sol(t_out[sel]).T
            V0[sel] = state["v0"] if in_contact else -1.0
        if in_contact:
            # peak force of the episode from the dense solution
            ts = np.linspace(t, t_stop, max(8, 4 * sol.t.size))
            fn = np.empty(ts.size)
            ys = sol.sol(ts).T
            dy = np.empty(ny)
            for i in range(ts.size):
                _rhs(ts[i], ys[i], p, state["v0"], dy, aux)
                fn[i] = aux[A_FN]
            if ev_pk:
                i = int(np.argmax(fn))
                if fn[i] > ev_pk[-1]:
                    ev_pk[-1], ev_tpk[-1] = fn[i], ts[i]
                ev_end[-1] = t_stop
        y = sol.y[:, -1].copy()
        t = t_stop
        if sol.status == 1:
            if in_contact:
                in_contact = False
                state["v0"] = -1.0
                dy = np.empty(ny)
                _rhs(t, y, p, -1.0, dy, aux)
                if ev_phi_end:
                    ev_phi_end[-1] = math.atan2(aux[A_EY], aux[A_EX])
                t = t + 1e-12
            else:
                in_contact = True
                dy = np.empty(ny)
                _rhs(t, y, p, -1.0, dy, aux)
                state["v0"] = max(aux[A_DDOT], 1e-3)
                ev_t.append(t)
                ev_v.append(aux[A_DDOT])
                ev_pk.append(0.0)
                ev_tpk.append(t)
                ev_end.append(np.nan)
                ev_phi.append(math.atan2(aux[A_EY], aux[A_EX]))
                ev_phi_end.append(np.nan)
                t = t + 1e-12
        elif sol.status < 0:
            raise ModelError(f"solve_ivp failed: {sol.message}")
    stats = {"method": f"solve_ivp-{method}", "nfev": int(nfev), "segments": n_seg}
    return (Y, V0, np.array(ev_t), np.array(ev_v), np.array(ev_pk), np.array(ev_tpk), np.array(ev_end),
            np.array(ev_phi), np.array(ev_phi_end), stats)


def _assemble(mech, joint, p, T, Y, V0, n_modes, ev_t, ev_v, ev_pk, ev_tpk, ev_end, ev_phi, ev_phi_end, stats,
              v_imp):
    aux = _postprocess(T, np.ascontiguousarray(Y), V0, p)
    if p[P_DRIVE] > 0.5:
        theta2 = Y[:, 4 + 2 * n_modes + N_WORK].copy()
        omega2 = Y[:, 4 + 2 * n_modes + N_WORK + 1].copy()
    else:
        theta2 = p[P_TH20] + p[P_W2] * T
        omega2 = np.full(T.size, p[P_W2])
    th4 = Y[:, 1]
    e = aux[:, [A_EX, A_EY]]
    c4, s4 = np.cos(th4), np.sin(th4)
    e_f = np.stack((e[:, 0] * c4 + e[:, 1] * s4, -e[:, 0] * s4 + e[:, 1] * c4), axis=1)
    delta = aux[:, A_DELTA]
    ddot = aux[:, A_DDOT]
    phase = np.where(delta > 0, CONTACT, FREE).astype(np.int8)
    # impact phase: compression part of episodes whose onset speed exceeded v_imp
    if ev_t.size:
        idx = np.searchsorted(ev_t, T, side="right") - 1
        ok = idx >= 0
        strong = np.zeros(T.size, bool)
        strong[ok] = ev_v[idx[ok]] >= v_imp
        same = np.zeros(T.size, bool)
        end = np.where(np.isnan(ev_end), np.inf, ev_end)
        same[ok] = T[ok] <= end[idx[ok]]
        phase[(phase == CONTACT) & strong & same & (ddot > 0)] = IMPACT
    k0 = 4 + 2 * n_modes
    ke, pe = _mechanical_energy(mech, p, T, Y, n_modes)
    pe = pe + np.where(delta > 0, p[P_K] * np.clip(delta, 0, None) ** (p[P_N] + 1) / (p[P_N] + 1), 0.0)
    return ClearanceResult(
        t_s=T, theta2=theta2, theta3=Y[:, 0], theta4=Y[:, 1], omega2=omega2, omega3=Y[:, 2],
        omega4=Y[:, 3], alpha3=aux[:, A_AL3], alpha4=aux[:, A_AL4], alpha2=aux[:, A_AL2], journal_xy_m=e, journal_xy_follower_m=e_f,
        penetration_m=delta, penetration_rate_m_s=ddot, slip_speed_m_s=aux[:, A_VT],
        contact_force_N=aux[:, [A_FX, A_FY]], normal_force_N=aux[:, A_FN], friction_force_N=aux[:, A_FT],
        phase=phase, input_torque_Nm=aux[:, A_T2], axial_compression_N=aux[:, A_PAX],
        modal_q=Y[:, 4:4 + n_modes], modal_qdot=Y[:, 4 + n_modes:4 + 2 * n_modes],
        work_crank_J=Y[:, k0], dissipated_damping_J=Y[:, k0 + 1], dissipated_friction_J=Y[:, k0 + 2],
        dissipated_modal_J=Y[:, k0 + 3], work_axial_J=Y[:, k0 + 4],
        energy_J=ke + pe, onset_t_s=np.asarray(ev_t), onset_speed_m_s=np.asarray(ev_v),
        onset_peak_force_N=np.asarray(ev_pk), onset_peak_t_s=np.asarray(ev_tpk), onset_end_t_s=np.asarray(ev_end),
        onset_direction_rad=np.asarray(ev_phi), end_direction_rad=np.asarray(ev_phi_end),
        mech=mech, joint=joint, stats=stats)


def impact_events(res: ClearanceResult, t_min: float = 0.0, min_flight_rad: float = math.radians(5.0),
                  min_speed_m_s: float = 0.05, merge_rad: float = math.radians(10.0)):
    """Group contact onsets into impacts (the thesis' "two impacts per revolution").

    An impact starts at a contact onset that follows a free flight of at least ``min_flight_rad`` of crank
    rotation with an approach speed >= ``min_speed_m_s``; every later onset (rebounds, further ejections)
    within ``merge_rad`` of crank rotation after that start belongs to it (its peak force is the maximum).
    Onsets before ``t_min`` are ignored. Returns (crank angle at onset, rad, unwrapped; time, s; peak normal
    force, N), one entry per impact.
    """
    ts, pk = res.onset_t_s, res.onset_peak_force_N
    th_on = np.interp(ts, res.t_s, res.theta2)
    prev_end = np.concatenate(([np.nan], res.onset_end_t_s[:-1]))
    th_prev = np.interp(np.nan_to_num(prev_end, nan=res.t_s[0]), res.t_s, res.theta2)
    flight = np.where(np.isfinite(prev_end), th_on - th_prev, np.nan)
    angles, times, peaks = [], [], []
    for i in range(ts.size):
        if ts[i] < t_min:
            continue
        if times and th_on[i] - angles[-1] < merge_rad:
            peaks[-1] = max(peaks[-1], pk[i])
            continue
        if np.isfinite(flight[i]) and flight[i] >= min_flight_rad and res.onset_speed_m_s[i] >= min_speed_m_s:
            times.append(ts[i])
            angles.append(th_on[i])
            peaks.append(pk[i])
    return np.array(angles), np.array(times), np.array(peaks)
