"""Contact force laws for the journal-in-sleeve clearance joint B (thesis §3.3, §5.2.2, eq. 18-22).

Normal force laws (penetration ``delta`` > 0 in m, penetration rate ``delta_dot`` in m/s):

* ``LANKARANI_NIKRAVESH`` (model 0):  F = K δ^n [1 + 3(1-e²)/4 · δ̇/δ̇0]
  (Lankarani & Nikravesh 1990, Hertz law with hysteresis damping; δ̇0 = approach speed at onset).
* ``ADAMS_IMPACT`` (model 1):          F = K δ^n + STEP(δ, 0, 0, d_max, C_max) · δ̇     (thesis eq. 20, 22)
* ``FLORES`` (model 2):                F = K δ^n [1 + 8(1-e)/(5e) · δ̇/δ̇0]   (Flores et al. 2011; valid for any e)

The total normal force is clamped at zero (no adhesion on the restitution side).

Tangential force: regularised Coulomb friction  F_t = -μ F_n · v_t / sqrt(v_t² + v_ε²).

Stiffness ``K`` (N/m^n): thesis eq. 21 (taken by the thesis from Flores/Lankarani, ref. [13])

    K = 4 / (3π (h_i + h_j)) · sqrt(R_i R_j / (R_j - R_i)),    h = (1 - ν²) / (π E),

with the conformal (internal) contact radius R_i R_j/(R_j - R_i) (the sleeve radius counts negative).
It is the Hertz sphere law applied to the journal/sleeve pair, as commonly done in the clearance-joint
literature; :func:`cylinder_linear_stiffness` gives the alternative line-contact (cylinder, length ℓ)
linearised law  F ≈ (π/4) E* ℓ δ  for comparison.

Parameter sets: ``ContactLaw()`` is the bare literature law (Flores, eq. 21, e = 0.5, frictionless);
:func:`rig_contact_law` is the rig's law used by ``steady_state_cycle`` (the same with dry friction
mu = ``RIG_FRICTION`` from labrig.rig; docs/model.md §D2, §D9).

All scalar kernels are numba-compiled so that they can be inlined in the joint's right-hand side.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from labrig.rig import CONTACT_FRICTION, CONTACT_RESTITUTION

LANKARANI_NIKRAVESH = 0
ADAMS_IMPACT = 1
FLORES = 2
MODEL_NAMES = {"lankarani-nikravesh": LANKARANI_NIKRAVESH, "adams-impact": ADAMS_IMPACT, "flores": FLORES}

#: Floor on the impact speed used by the hysteresis laws (m/s): a near-grazing onset would otherwise
#: give an unbounded damping coefficient.
MIN_IMPACT_SPEED = 1.0e-3


@dataclass(frozen=True)
class ContactLaw:
    """Parameters of the normal + tangential contact law.

    Attributes
    ----------
    model : str          ``"flores"`` (default: accurate for any e; LN over-predicts the rebound for e < 0.9)
                         | ``"lankarani-nikravesh"`` | ``"adams-impact"``
    stiffness : float    K in N/m^exponent (None -> thesis eq. 21 from the radii and materials)
    exponent : float     n (-), 1.5 for Hertz
    restitution : float  e (-), hysteresis laws only
    c_max : float        ADAMS IMPACT maximum damping (N·s/m)
    d_max : float        ADAMS IMPACT full-damping penetration (m)
    friction : float     Coulomb coefficient μ (-)
    friction_velocity : float   regularisation speed v_ε (m/s)
    """

    model: str = "flores"
    stiffness: float | None = None
    exponent: float = 1.5
    restitution: float = 0.5
    c_max: float = 100.0
    d_max: float = 1.0e-5
    friction: float = 0.0
    friction_velocity: float = 1.0e-3

    @property
    def model_id(self) -> int:
        try:
            return MODEL_NAMES[self.model]
        except KeyError:
            raise ValueError(f"unknown contact model {self.model!r}; use one of {sorted(MODEL_NAMES)}") from None


#: Contact law of the rig's joint B as used by :func:`labrig.analysis.model.response.steady_state_cycle` by default
#: (docs/model.md §D2): Flores hysteresis, thesis eq. 21 stiffness, restitution and Coulomb friction from
#: labrig.rig (CONTACT_RESTITUTION, CONTACT_FRICTION: the one-point calibration). The law identified against all
#: the thesis' points is ``rig_contact_law(friction=IDENTIFIED_RIG["friction"], ...)``, see
#: :func:`labrig.analysis.model.response.identified_cycle`. ``ContactLaw()`` stays the bare, frictionless law.
RIG_FRICTION = CONTACT_FRICTION
RIG_RESTITUTION = CONTACT_RESTITUTION


def rig_contact_law(**changes) -> ContactLaw:
    """The rig's contact law (see ``RIG_FRICTION``); keyword arguments override fields, e.g.
    ``rig_contact_law(stiffness=...)`` for another stiffness (``stiffness=None`` is thesis eq. 21)."""
    kw = dict(model="flores", stiffness=None, exponent=1.5, restitution=RIG_RESTITUTION, friction=RIG_FRICTION)
    kw.update(changes)
    return ContactLaw(**kw)


def compliance_h(youngs_modulus_Pa: float, poisson: float) -> float:
    """Material constant h = (1 - ν²)/(π E) of thesis eq. 21 (1/Pa)."""
    return (1.0 - poisson**2) / (math.pi * youngs_modulus_Pa)


def hertz_stiffness_eq21(journal_radius_m: float, sleeve_radius_m: float, E_journal_Pa: float = 207e9,
                         E_sleeve_Pa: float = 207e9, nu_journal: float = 0.29, nu_sleeve: float = 0.29) -> float:
    """Contact stiffness K (N/m^1.5) of thesis eq. 21 for a journal inside a sleeve (conformal contact).

    Raises ValueError if the sleeve is not larger than the journal.
    """
    if sleeve_radius_m <= journal_radius_m:
        raise ValueError("sleeve radius must exceed journal radius for a clearance joint")
    h = compliance_h(E_journal_Pa, nu_journal) + compliance_h(E_sleeve_Pa, nu_sleeve)
    r_eff = journal_radius_m * sleeve_radius_m / (sleeve_radius_m - journal_radius_m)
    return 4.0 / (3.0 * math.pi * h) * math.sqrt(r_eff)


def cylinder_linear_stiffness(length_m: float, E_journal_Pa: float = 207e9, E_sleeve_Pa: float = 207e9,
                              nu_journal: float = 0.29, nu_sleeve: float = 0.29) -> float:
    """Linearised Hertz line-contact stiffness (π/4) E* ℓ (N/m), E* = 1/((1-ν1²)/E1 + (1-ν2²)/E2).

    Johnson's cylinder law is F ≈ (π/4) E* ℓ δ up to a logarithmic factor; use with ``exponent=1``.
    """
    e_star = 1.0 / ((1 - nu_journal**2) / E_journal_Pa + (1 - nu_sleeve**2) / E_sleeve_Pa)
    return math.pi / 4.0 * e_star * length_m


@njit(cache=True)
def step_function(x: float, x0: float, h0: float, x1: float, h1: float) -> float:
    """ADAMS STEP (cubic): h0 for x<=x0, h1 for x>=x1, smooth cubic in between (thesis eq. 22)."""
    if x <= x0:
        return h0
    if x >= x1:
        return h1
    u = (x - x0) / (x1 - x0)
    return h0 + (h1 - h0) * u * u * (3.0 - 2.0 * u)


@njit(cache=True)
def normal_force(delta: float, delta_dot: float, model: int, K: float, n: float, e: float,
                 c_max: float, d_max: float, v0: float) -> tuple:
    """Normal contact force and its elastic part (N, N) for penetration delta (m), rate delta_dot (m/s).

    v0 is the approach speed at contact onset (m/s), used by the hysteresis models; it is floored at
    MIN_IMPACT_SPEED. Returns (F_total >= 0, F_elastic).
    """
    if delta <= 0.0:
        return 0.0, 0.0
    fel = K * delta**n
    if model == 1:
        f = fel + step_function(delta, 0.0, 0.0, d_max, c_max) * delta_dot
    else:
        v = v0 if v0 > MIN_IMPACT_SPEED else MIN_IMPACT_SPEED
        if model == 0:
            chi = 3.0 * (1.0 - e * e) / (4.0 * v)
        else:
            chi = 8.0 * (1.0 - e) / (5.0 * e * v)
        f = fel * (1.0 + chi * delta_dot)
    if f < 0.0:
        f = 0.0
    return f, fel


@njit(cache=True)
def friction_force(fn: float, v_t: float, mu: float, v_eps: float) -> float:
    """Regularised Coulomb friction along the tangent (N): -μ F_n v_t / sqrt(v_t² + v_ε²)."""
    return -mu * fn * v_t / math.sqrt(v_t * v_t + v_eps * v_eps)


def normal_force_array(delta, delta_dot, law: ContactLaw, K: float, v0: float = 1.0) -> np.ndarray:
    """Vectorised convenience wrapper of :func:`normal_force` (N)."""
    d = np.atleast_1d(np.asarray(delta, float))
    dd = np.broadcast_to(np.asarray(delta_dot, float), d.shape)
    out = np.empty_like(d)
    for i in range(d.size):
        out[i] = normal_force(d[i], dd[i], law.model_id, K, law.exponent, law.restitution, law.c_max,
                              law.d_max, v0)[0]
    return out


@njit(cache=True)
def _single_impact(m, v_in, model, K, n, e, c_max, d_max, dt):
    # point mass m approaching a rigid wall at v_in; velocity-Verlet-like RK4 through the contact
    x = 0.0
    v = v_in
    t = 0.0
    fmax = 0.0
    while True:
        # RK4 on (x, v)
        def acc(xx, vv):
            return -normal_force(xx, vv, model, K, n, e, c_max, d_max, v_in)[0] / m
        k1x = v
        k1v = acc(x, v)
        k2x = v + 0.5 * dt * k1v
        k2v = acc(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
        k3x = v + 0.5 * dt * k2v
        k3v = acc(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
        k4x = v + dt * k3v
        k4v = acc(x + dt * k3x, v + dt * k3v)
        x += dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v += dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        t += dt
        f = normal_force(x, v, model, K, n, e, c_max, d_max, v_in)[0]
        if f > fmax:
            fmax = f
        if x <= 0.0 and t > dt:
            break
        if t > 1.0:
            break
    return -v, t, fmax


def single_impact(mass_kg: float, approach_speed_m_s: float, law: ContactLaw, K: float,
                  dt: float | None = None) -> tuple[float, float, float]:
    """Free body of ``mass_kg`` hitting a wall of the sleeve at ``approach_speed_m_s``.

    Returns (rebound speed m/s, contact duration s, peak force N); the ratio rebound/approach is the
    effective coefficient of restitution of the law. The contact duration is estimated from the Hertz
    formula to choose ``dt`` (1/2000 of it) when not given.
    """
    n = law.exponent
    if dt is None:
        # Hertz impact duration ~ 2.94 (m²/(K² v))^(1/(n+1)) · ... use the general scaling
        dmax = ((n + 1) * mass_kg * approach_speed_m_s**2 / (2 * K)) ** (1.0 / (n + 1))
        dt = 3.0 * dmax / approach_speed_m_s / 2000.0
    return _single_impact(mass_kg, approach_speed_m_s, law.model_id, K, n, law.restitution, law.c_max,
                          law.d_max, dt)
