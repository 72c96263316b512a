"""Flexible coupler: Euler-Bernoulli beam, pinned-pinned bending modes in the coupler chord frame.

Model (docs/model.md, "Flexible coupler")
-------------------------------------------------
The coupler A->B (length L, bending stiffness EI = E b t³/12, mass per length ρA = m3/L) deflects
w(x, t) = Σ_k q_k(t) sin(kπx/L) transversely to its chord (the chord frame keeps w(0) = w(L) = 0, so the pin
positions, and hence the clearance-joint geometry, depend only on the chord angle theta3).
Modal constants (unnormalised shapes φ_k = sin(kπx/L)):

    Mq  = ∫ρA φ_k² dx = ρA L/2                 modal mass
    S_k = ∫ρA φ_k dx  = ρA L (1 - (-1)^k)/(kπ)  (translation participation)
    H_k = ∫ρA x φ_k dx = ρA L² (-1)^(k+1)/(kπ)  (rotation participation about A)
    ω_k = (kπ/L)² sqrt(EI/ρA)                  (closed form, pinned-pinned)
    P_k = k²π² EI / L²                          (Euler load of mode k; P_1 the buckling load)

Modal equation with the chord motion (a_A, theta3) given (ideal joint) — the d'Alembert inertia load of the
rigid-body acceleration field a(x) = a_A + alpha3 k x (x e3) - omega3² x e3, transverse part n3·a_A + alpha3 x:

    Mq (q_k'' + 2ζ ω_k q_k' + [ω_k² (1 - P(t)/P_k) - omega3²] q_k) = -S_k n3·(a_A - g) - H_k alpha3

P(t) is the axial compression (geometric stiffness, taken from the end force at B), omega3² the centrifugal
softening. The steady state is the periodic solution over one crank revolution (monodromy matrix, exact
for the linear time-periodic equation). Mid-span bending strain on the two faces:

    ε_top = -(t/2) w''(L/2) = (t/2) Σ q_k (kπ/L)² sin(kπ/2),   ε_bottom = -ε_top

("top" is the +n3 face, n3 = (-sin θ3, cos θ3), i.e. the left side looking from A to B).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit

from labrig.errors import UsageError
from labrig.rig import rpm_to_rad_s

from .mechanism import Coupler, Mechanism


class BucklingWarning(UserWarning):
    """The coupler's axial compression approaches or exceeds its Euler buckling load."""


@dataclass(frozen=True)
class BeamModes:
    """Pinned-pinned modal data of a coupler bar (SI units; arrays have one entry per mode)."""

    length_m: float
    EI: float
    rho_A: float
    thickness_m: float
    modal_mass: float
    S: np.ndarray
    H: np.ndarray
    omega_rad_s: np.ndarray
    euler_load_N: np.ndarray

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega_rad_s / (2 * math.pi)

    @property
    def curvature_per_q(self) -> np.ndarray:
        """-w''(L/2) per unit q_k (1/m²)."""
        k = np.arange(1, self.S.size + 1)
        return (k * math.pi / self.length_m) ** 2 * np.sin(k * math.pi / 2)


def bar_mass_per_length(coupler: Coupler) -> float:
    """Mass per unit length of the plain bar, density · width · thickness (kg/m)."""
    return coupler.density_kg_m3 * coupler.width_m * coupler.thickness_m


def beam_modes(coupler: Coupler, length_m: float, n_modes: int = 3, mass_kg: float | None = None) -> BeamModes:
    """Modal constants of the coupler as a uniform pinned-pinned Euler-Bernoulli beam.

    ρA = density · width · thickness (the bar itself; the end hardware included in ``coupler.mass_kg`` sits at
    the pins, where the pinned-pinned modes have nodes), or ``mass_kg / length_m`` when ``mass_kg`` is given.
    EI = E b t³/12.
    """
    if n_modes < 1:
        raise UsageError("n_modes must be >= 1")
    L = length_m
    EI = coupler.youngs_modulus_Pa * coupler.width_m * coupler.thickness_m**3 / 12.0
    rho_A = bar_mass_per_length(coupler) if mass_kg is None else mass_kg / L
    k = np.arange(1, n_modes + 1)
    S = rho_A * L * (1 - (-1.0) ** k) / (k * math.pi)
    H = rho_A * L**2 * (-1.0) ** (k + 1) / (k * math.pi)
    omega = (k * math.pi / L) ** 2 * math.sqrt(EI / rho_A)
    P = k**2 * math.pi**2 * EI / L**2
    return BeamModes(L, EI, rho_A, coupler.thickness_m, rho_A * L / 2, S, H, omega, P)


def natural_frequencies_fd(coupler: Coupler, length_m: float, n_modes: int = 3, n_nodes: int = 400,
                           mass_kg: float | None = None) -> np.ndarray:
    """Pinned-pinned natural frequencies (Hz) from a finite-difference eigen solution of EI w'''' = ρA ω² w.

    Central differences on ``n_nodes`` interior nodes, pinned ends (w = 0, w'' = 0 via odd ghost nodes);
    an independent check of the closed form (error O(h²)).
    """
    EI = coupler.youngs_modulus_Pa * coupler.width_m * coupler.thickness_m**3 / 12.0
    rho_A = bar_mass_per_length(coupler) if mass_kg is None else mass_kg / length_m
    n = n_nodes
    h = length_m / (n + 1)
    D2 = (np.diag(np.full(n, -2.0)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)) / h**2
    D4 = D2 @ D2   # w = 0 and w'' = 0 at the ends: D2 with Dirichlet rows applied twice
    lam = np.sort(np.linalg.eigvalsh(EI / rho_A * D4))[:n_modes]
    return np.sqrt(lam) / (2 * math.pi)


def strain_midspan(q: np.ndarray, modes: BeamModes) -> tuple[np.ndarray, np.ndarray]:
    """Mid-span bending strain (top, bottom) in microstrain from modal coordinates q (N, n_modes) in m."""
    q = np.atleast_2d(q)
    kappa = q[:, : modes.S.size] @ modes.curvature_per_q[: q.shape[1]]
    top = 0.5 * modes.thickness_m * kappa * 1e6
    return top, -top


def check_buckling(compression_N: np.ndarray, modes: BeamModes, coupler_name: str = "coupler",
                   warn_ratio: float = 0.5) -> float:
    """Ratio of the peak axial compression to the Euler load P_1; warns (BucklingWarning) above ``warn_ratio``."""
    pmax = float(np.max(compression_N)) if np.size(compression_N) else 0.0
    ratio = pmax / modes.euler_load_N[0]
    if ratio >= 1.0:
        warnings.warn(f"{coupler_name}: peak axial compression {pmax:.1f} N exceeds the Euler load "
                      f"{modes.euler_load_N[0]:.1f} N (ratio {ratio:.2f}); the bar buckles — the linear modal "
                      f"strain is not valid (thesis: 'nearly plastic deformation')", BucklingWarning, stacklevel=2)
    elif ratio >= warn_ratio:
        warnings.warn(f"{coupler_name}: peak axial compression {pmax:.1f} N is {ratio:.0%} of the Euler load "
                      f"{modes.euler_load_N[0]:.1f} N; strong geometric softening of the first bending mode",
                      BucklingWarning, stacklevel=2)
    return ratio


@njit(cache=True)
def _periodic_mode(T, stiff, force, c):
    """Periodic solution of q'' + c q' + stiff(t) q = force(t) over one period T (RK4, samples at 2N+1 half
    steps, N steps). Returns q, qd at the N+1 grid points (first = last) and the two Floquet multipliers'
    largest modulus."""
    n = (stiff.size - 1) // 2
    h = T / n
    # columns: homogeneous (1,0), (0,1), particular (0,0)
    X = np.zeros((3, 2))
    X[0, 0] = 1.0
    X[1, 1] = 1.0
    for i in range(n):
        k0 = 2 * i
        for col in range(3):
            fr = 1.0 if col == 2 else 0.0
            q, v = X[col, 0], X[col, 1]
            a1q, a1v = v, fr * force[k0] - c * v - stiff[k0] * q
            q2, v2 = q + 0.5 * h * a1q, v + 0.5 * h * a1v
            a2q, a2v = v2, fr * force[k0 + 1] - c * v2 - stiff[k0 + 1] * q2
            q3, v3 = q + 0.5 * h * a2q, v + 0.5 * h * a2v
            a3q, a3v = v3, fr * force[k0 + 1] - c * v3 - stiff[k0 + 1] * q3
            q4, v4 = q + h * a3q, v + h * a3v
            a4q, a4v = v4, fr * force[k0 + 2] - c * v4 - stiff[k0 + 2] * q4
            X[col, 0] = q + h / 6 * (a1q + 2 * a2q + 2 * a3q + a4q)
            X[col, 1] = v + h / 6 * (a1v + 2 * a2v + 2 * a3v + a4v)
    Phi = np.empty((2, 2))
    Phi[0, 0], Phi[1, 0] = X[0, 0], X[0, 1]
    Phi[0, 1], Phi[1, 1] = X[1, 0], X[1, 1]
    M = np.eye(2) - Phi
    x0 = np.linalg.solve(M, X[2])
    tr = Phi[0, 0] + Phi[1, 1]
    det = Phi[0, 0] * Phi[1, 1] - Phi[0, 1] * Phi[1, 0]
    disc = tr * tr / 4 - det
    if disc >= 0:
        rho = max(abs(tr / 2 + math.sqrt(disc)), abs(tr / 2 - math.sqrt(disc)))
    else:
        rho = math.sqrt(det)
    # second pass from the periodic initial condition
    Q = np.empty(n + 1)
    V = np.empty(n + 1)
    q, v = x0[0], x0[1]
    Q[0], V[0] = q, v
    for i in range(n):
        k0 = 2 * i
        a1q, a1v = v, force[k0] - c * v - stiff[k0] * q
        q2, v2 = q + 0.5 * h * a1q, v + 0.5 * h * a1v
        a2q, a2v = v2, force[k0 + 1] - c * v2 - stiff[k0 + 1] * q2
        q3, v3 = q + 0.5 * h * a2q, v + 0.5 * h * a2v
        a3q, a3v = v3, force[k0 + 1] - c * v3 - stiff[k0 + 1] * q3
        q4, v4 = q + h * a3q, v + h * a3v
        a4q, a4v = v4, force[k0 + 2] - c * v4 - stiff[k0 + 2] * q4
        q = q + h / 6 * (a1q + 2 * a2q + 2 * a3q + a4q)
        v = v + h / 6 * (a1v + 2 * a2v + 2 * a3v + a4v)
        Q[i + 1], V[i + 1] = q, v
    return Q, V, rho


@dataclass
class IdealStrainResponse:
    """Periodic flexible-coupler response with ideal joints over one revolution (crank angle grid)."""

    crank_angle_rad: np.ndarray
    q: np.ndarray                      # (n, n_modes) m
    strain_top_microstrain: np.ndarray
    strain_bottom_microstrain: np.ndarray
    axial_compression_N: np.ndarray
    modes: BeamModes
    floquet_max: float                 # largest Floquet multiplier modulus (>1: parametric instability)
    buckling_ratio: float


def ideal_joint_strain(mech: Mechanism, speed_rpm: float, n_modes: int = 3, n_grid: int = 3600,
                       theta2_0: float = 0.0, geometric_stiffness: bool = True,
                       warn: bool = True) -> IdealStrainResponse:
    """Steady-state (periodic) mid-span strain of the coupler with ideal joints at constant crank speed.

    The chord follows the rigid kinematics; the axial compression P is the component of the pin force at B on
    the coupler along B->A (kinetostatics R43). Returns values on the grid theta2_0 + 2π i/n_grid.
    """
    from .kinematics import kinematics
    from .kinetostatics import kinetostatics

    if mech.coupler is None:
        raise UsageError("mech.coupler is needed for the flexible coupler (default_mechanism(coupler=...))")
    modes = beam_modes(mech.coupler, mech.L3, n_modes)
    w2 = rpm_to_rad_s(speed_rpm)
    T = 2 * math.pi / w2
    # RK4 needs ω_max h well below its stability limit; refine the integration grid if needed
    sub = max(1, int(math.ceil(modes.omega_rad_s[-1] * (T / n_grid) / 0.5)))
    n = n_grid * sub
    th = theta2_0 + np.linspace(0.0, 2 * math.pi, 2 * n + 1)
    kin = kinematics(mech, th, w2)
    fr = kinetostatics(mech, th, w2)
    th3 = kin.theta3
    e3 = np.stack((np.cos(th3), np.sin(th3)), axis=1)
    n3 = np.stack((-np.sin(th3), np.cos(th3)), axis=1)
    aA = -mech.L2 * w2**2 * np.stack((np.cos(th), np.sin(th)), axis=1)
    g = mech.gravity_vector
    an = np.einsum("ij,ij->i", aA - g, n3)
    P = -np.einsum("ij,ij->i", fr.R43, e3)
    Q = np.empty((n_grid, n_modes))
    rho_max = 0.0
    c_zeta = mech.coupler.damping_ratio
    for k in range(n_modes):
        wk = modes.omega_rad_s[k]
        stiff = wk**2 * (1 - (P / modes.euler_load_N[k] if geometric_stiffness else 0.0)) - kin.omega3**2
        force = -(modes.S[k] * an + modes.H[k] * kin.alpha3) / modes.modal_mass
        qk, _, rho = _periodic_mode(T, np.ascontiguousarray(stiff), np.ascontiguousarray(force), 2 * c_zeta * wk)
        Q[:, k] = qk[:-1][::sub]
        rho_max = max(rho_max, rho)
    top, bot = strain_midspan(Q, modes)
    Pg = P[:-1:2][::sub]
    ratio = check_buckling(Pg, modes, mech.coupler.name) if warn else float(np.max(Pg) / modes.euler_load_N[0])
    if rho_max > 1.0 and warn:
        warnings.warn(f"{mech.coupler.name} at {speed_rpm:g} rpm: parametric instability (Floquet multiplier "
                      f"{rho_max:.3f} > 1) — no bounded periodic strain", BucklingWarning, stacklevel=2)
    return IdealStrainResponse(th[:-1:2][::sub], Q, top, bot, Pg, modes, rho_max, ratio)
