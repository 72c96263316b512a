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

from labrig.errors import ModelError, UsageError
from labrig.rig import (ACCEL_SENSOR_DISTANCE_M, DEFAULT_SPEED_RPM, FLYWHEEL_KG_M2, MOTOR_RESISTANCE_OHM, MOTOR_ROTOR_INERTIA_KG_M2, rpm_to_rad_s,
                        MOTOR_TORQUE_CONSTANT_NM_A, PULLEY_RATIO)

from .contact import ContactLaw, hertz_stiffness_eq21
from .kinematics import kinematics
from .mechanism import Mechanism

from ._clearance_kernel import (A_AL2, A_AL3, A_AL4, A_DDOT, A_DELTA, A_EX, A_EY, A_FN, A_FT, A_FX, A_FY, A_PAX,
                                A_T2, A_VT, CONTACT, FREE, IMPACT, JOURNAL_RADIUS_M, MAX_MODES, N_AUX, N_WORK,
                                P_B3, P_B4, P_C, P_CMAX, P_DMAX, P_DRIVE, P_E, P_EI, P_G, P_GX, P_H, P_J2, P_J4,
                                P_JA, P_JSIDE, P_JTOT, P_K, P_KS, P_KT, P_L1, P_L2, P_L3, P_L4, P_M2, P_M2RG2,
                                P_M3, P_M3RG3, P_M4, P_M4RG4, P_MM, P_MODEL, P_MQ, P_MU, P_N, P_NM, P_PHIB3, P_PK,
                                P_RATIO, P_RES, P_RHOA, P_RJ, P_RS, P_S, P_S0, P_SIZE, P_TH1, P_TH20, P_VEPS,
                                P_VOLT, P_W2, P_WK, P_ZETA, _A, _B, _C, _E, _integrate, _penetration,
                                _postprocess, _rhs)


# --------------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClearanceJoint:
    """Joint B: a journal of radius ``journal_radius_m`` in a sleeve.

    ``clearance_m`` is the radial clearance c = sleeve radius - journal radius (thesis "1 mm" = 0.5 mm radial).
    Materials default to steel (E = 207 GPa, ν = 0.29). ``law.stiffness=None`` -> thesis eq. 21.
    ``journal_on`` is the link that carries the journal, ``"coupler"`` (default: the thesis does not say; the
    coupler bars are the exchangeable parts and carry the pins) or ``"follower"``; it decides which link gets
    the friction couple R_j F_t and which -R_s F_t.
    """

    clearance_m: float = 0.5e-3
    journal_radius_m: float = JOURNAL_RADIUS_M
    law: ContactLaw = field(default_factory=ContactLaw)
    youngs_modulus_Pa: float = 207e9
    poisson: float = 0.29
    journal_on: str = "coupler"

    def __post_init__(self) -> None:
        if self.journal_on not in ("coupler", "follower"):
            raise UsageError(f"journal_on must be 'coupler' or 'follower', not {self.journal_on!r}")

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
        return self.torque_constant_Nm_A * self.pulley_ratio * rpm_to_rad_s(speed_rpm)


@dataclass
class ClearanceResult:
    """Time histories of a clearance-joint simulation (one row per output time).

    Forces are those acting on the coupler at B from the follower, in the ground frame (N) (on the journal when
    the journal is on the coupler, the default).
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

    def follower_point_acceleration(self, distance_from_B: float = ACCEL_SENSOR_DISTANCE_M) -> np.ndarray:
        """Acceleration (N,2) in m/s² (ground frame) of the follower point at ``distance_from_B`` toward C."""
        r = self.mech.L4 - distance_from_B
        e4 = np.stack((np.cos(self.theta4), np.sin(self.theta4)), axis=1)
        n4 = np.stack((-np.sin(self.theta4), np.cos(self.theta4)), axis=1)
        return r * (self.alpha4[:, None] * n4 - (self.omega4**2)[:, None] * e4)

    def follower_sensor_acceleration(self, distance_from_B: float = ACCEL_SENSOR_DISTANCE_M) -> np.ndarray:
        """Acceleration along the sensor axis n4 = (-sin θ4, cos θ4) (perpendicular to the follower, positive
        toward increasing θ4, i.e. counter-clockwise), m/s²: α4 (L4 - d)."""
        return self.alpha4 * (self.mech.L4 - distance_from_B)


def build_parameters(mech: Mechanism, joint: ClearanceJoint, speed_rpm: float, theta2_0: float = 0.0,
                     n_modes: int = 0, drive: "Drive | None" = None, direction: int = 1) -> np.ndarray:
    """Pack the model into the float vector used by the compiled kernels (``direction`` -1: the crank turns
    clockwise)."""
    from .flexible import beam_modes

    p = np.zeros(P_SIZE)
    p[P_L1], p[P_L2], p[P_L3], p[P_L4], p[P_TH1] = mech.L1, mech.L2, mech.L3, mech.L4, mech.theta1
    p[P_TH20] = theta2_0
    if direction not in (1, -1):
        raise UsageError(f"direction must be 1 (counter-clockwise) or -1 (clockwise), not {direction!r}")
    p[P_W2] = direction * rpm_to_rad_s(speed_rpm)
    p[P_M2], p[P_M3], p[P_M4] = mech.m2, mech.m3, mech.m4
    p[P_J2] = mech.I2 + mech.m2 * mech.rg2**2
    p[P_J4] = mech.I4 + mech.m4 * mech.rg4**2
    p[P_M3RG3], p[P_M4RG4], p[P_M2RG2] = mech.m3 * mech.rg3, mech.m4 * mech.rg4, mech.m2 * mech.rg2
    gvec = mech.gravity_vector
    p[P_GX], p[P_G] = gvec[0], -gvec[1]
    if joint.clearance_m <= 0:
        raise UsageError("the clearance simulation needs clearance_m > 0; use the kinetostatics for the ideal joint")
    p[P_C] = joint.clearance_m
    p[P_RJ] = joint.journal_radius_m
    p[P_RS] = joint.sleeve_radius_m
    p[P_JSIDE] = 0.0 if joint.journal_on == "coupler" else 1.0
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
        p[P_VOLT] = direction * drive.supply_voltage(speed_rpm)
    return p


def rigid_initial_state(mech: Mechanism, speed_rpm: float, theta2_0: float = 0.0, n_modes: int = 0,
                        drive: bool = False, direction: int = 1) -> np.ndarray:
    """State with the journal centred (ideal-joint kinematics at theta2_0), modes at rest, works zero; with a
    drive the crank angle and speed are appended (theta2_0, nominal speed)."""
    w2 = direction * rpm_to_rad_s(speed_rpm)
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
        pe += 0.5 * p[P_MQ] * p[P_WK + k] ** 2 * q**2 - (n3 @ mech.gravity_vector) * p[P_S + k] * q
    gx, gy = mech.gravity_vector
    if mech.gravity:
        # -g·r of each link's centre of mass
        def height(c, s):
            return -(gx * c + gy * s)
        pe += (mech.m2 * mech.rg2 * height(np.cos(th2), np.sin(th2))
               + mech.m3 * (L2 * height(np.cos(th2), np.sin(th2)) + mech.rg3 * height(np.cos(th3), np.sin(th3)))
               + mech.m4 * mech.rg4 * height(np.cos(th4), np.sin(th4)))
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
             max_events: int = 200_000, drive: Drive | None = None, direction: int = 1) -> ClearanceResult:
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
    direction : 1 = crank counter-clockwise (the default), -1 = clockwise
    """
    if speed_rpm <= 0 or duration_s <= 0:
        raise UsageError("speed_rpm and duration_s must be positive")
    p = build_parameters(mech, joint, speed_rpm, theta2_0, n_modes, drive, direction)
    if y0 is None:
        y0 = rigid_initial_state(mech, speed_rpm, theta2_0, n_modes, drive is not None, direction)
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
