"""The compiled core of the clearance-joint model (numba): the state's parameter layout, the right-hand side
of the equations of motion, and the Dormand-Prince 5(4) integrator with located contact onsets.

:mod:`labrig.analysis.model.clearance` builds the parameter vector, runs this core and assembles the results;
the equations are documented there. Split out so that each file stays small enough to hold in one's head.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact import friction_force, normal_force

MAX_MODES = 8
FREE, CONTACT, IMPACT = 0, 1, 2
JOURNAL_RADIUS_M = 3.5e-3  # journal diameter 7 mm (thesis §3.3)

# parameter-vector layout ------------------------------------------------------------------------
(P_L1, P_L2, P_L3, P_L4, P_TH1, P_TH20, P_W2, P_M2, P_M3, P_M4, P_J2, P_J4, P_M3RG3, P_M4RG4, P_M2RG2,
 P_G, P_C, P_RJ, P_RS, P_MODEL, P_K, P_N, P_E, P_CMAX, P_DMAX, P_MU, P_VEPS, P_KS, P_S0, P_B3, P_B4,
 P_NM, P_RHOA, P_ZETA, P_EI, P_MQ, P_JA, P_GX, P_JSIDE) = range(39)
# P_G = -g_y, P_GX = g_x (g = mech.gravity_vector); P_JSIDE: 0 journal on the coupler, 1 on the follower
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
    # pin centres at B on the coupler (B3) and on the follower (B4); the journal is on the coupler
    # (P_JSIDE = 0) or on the follower (1), the sleeve on the other link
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
    sgn = 1.0 if p[P_JSIDE] < 0.5 else -1.0     # journal centre minus sleeve centre = sgn (B3 - B4)
    if r > 0.0:
        nx = sgn * ex / r                          # normal from the sleeve centre to the journal centre
        ny = sgn * ey / r
        dvx = sgn * (vbx3 - vbx4)                  # journal centre velocity relative to the sleeve centre
        dvy = sgn * (vby3 - vby4)
        ddot = dvx * nx + dvy * ny
        if sgn > 0.0:
            vt = -dvx * ny + dvy * nx + w3 * p[P_RJ] - w4 * p[P_RS]
        else:
            vt = -dvx * ny + dvy * nx + w4 * p[P_RJ] - w3 * p[P_RS]
        if delta > 0.0:
            vloc = v0
            if vloc < 0.0:
                vloc = ddot
            fn, fel = normal_force(delta, ddot, int(p[P_MODEL]), p[P_K], p[P_N], p[P_E], p[P_CMAX],
                                   p[P_DMAX], vloc)
            ft = friction_force(fn, vt, p[P_MU], p[P_VEPS])
            fx = -fn * nx - ft * ny
            fy = -fn * ny + ft * nx
    # (fx, fy) is the force on the journal; on the coupler it is sgn (fx, fy). Friction couples: the journal's
    # link gets R_j F_t, the sleeve's link -R_s F_t
    fx *= sgn
    fy *= sgn
    if sgn > 0.0:
        couple3 = p[P_RJ] * ft
        couple4 = -p[P_RS] * ft
    else:
        couple3 = -p[P_RS] * ft
        couple4 = p[P_RJ] * ft
    gy = -p[P_G]
    gx = p[P_GX]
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
    aeffx = aax - gx
    aeffy = aay - gy
    an = -aeffx * s3 + aeffy * c3           # n3·(a_A - g)
    ae3 = aeffx * c3 + aeffy * s3           # e3·(a_A - g)
    # theta3 row (Lagrange, chord frame): moment about A of the applied forces (the spring at its deflected
    # point) - m3 rg3 n3·(a_A - g) + e3·(a_A - g) sum S q - 2 omega3 Mq sum q q'; (J_A + Mq sum q²) on alpha3
    M3 = (_cross(L3 * c3, L3 * s3, fx, fy) + couple3
          + _cross(p[P_B3] * c3 - wb3 * s3, p[P_B3] * s3 + wb3 * c3, fsx, fsy)
          - m3rg3 * an + ssq * ae3 - 2.0 * w3 * qqd)
    # moment about C on the follower
    M4 = (-_cross(L4 * c4, L4 * s4, fx, fy) + couple4 - _cross(p[P_B4] * c4, p[P_B4] * s4, fsx, fsy)
          + p[P_M4RG4] * _cross(c4, s4, gx, gy))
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
    rA0x = (p[P_M3] * aax - m3rg3 * w3 * w3 * c3 - 2.0 * w3 * ssqd * c3 + w3 * w3 * ssq * s3 - fx - fsx
            - p[P_M3] * gx)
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
        rhs[n] = tdrive - _cross(L2 * c2, L2 * s2, rA0x, rA0y) + p[P_M2RG2] * _cross(c2, s2, gx, gy)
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
        T2 = _cross(L2 * c2, L2 * s2, rAx, rAy) - p[P_M2RG2] * _cross(c2, s2, gx, gy)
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
