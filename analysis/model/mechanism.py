"""Description of the rig's four-bar mechanism: links, masses, inertias, couplers, spring.

Lengths in metres, masses in kilograms, inertias in kg·m² about each link's own centre of mass.
The values are the rig's facts in :mod:`labrig.rig` (thesis Table 1); this module writes none of them again.
Defaults follow the thesis' Table 1 (see docs/model.md for the provenance of every value and
for the consistency check of the printed inertias).

Public API
----------
Mechanism, Coupler, Spring          frozen dataclasses (field names are relied on elsewhere)
COUPLERS                            the five coupler bars of the rig, by name
default_mechanism(coupler, **kw)    a Mechanism for one coupler, every value overridable
parse_params(items)                 "K=V" strings (CLI ``--param``) -> override dict
load_params_toml(path)              a TOML file -> override dict (same names)
check_consistency(mech)             physical plausibility warnings (list of one-line strings)
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from labrig.errors import ModelError, UsageError
from labrig.rig import (BAR_WIDTH_M, COUPLER_BENDING_MODES, COUPLER_DAMPING_RATIO, COUPLER_LENGTH_M,  # noqa: F401
                        COUPLER_MASSES_KG, COUPLER_NAMES, CRANK_CG_FROM_O_M, CRANK_INERTIA_KG_M2, CRANK_LENGTH_M,
                        CRANK_MASS_KG, DEFAULT_COUPLER, DENSITY_KG_M3, FOLLOWER_LENGTH_M, FOLLOWER_MASS_KG,
                        GRAVITY_ANGLE_RAD, GRAVITY_M_S2, GROUND_ANGLE_RAD, GROUND_LENGTH_M, IDENTIFIED_RIG,
                        RIGID_COUPLER, SPRING_FREE_LENGTH_M, SPRING_OPTIMUM_B3_M, SPRING_OPTIMUM_B4_M,
                        SPRING_STIFFNESS_N_PER_M, THESIS_PRINTED_I3_KG_M2, THESIS_PRINTED_I4_KG_M2,
                        YOUNGS_MODULUS_PA, coupler_material, coupler_thickness_m)


@dataclass(frozen=True)
class Coupler:
    """A coupler bar of the rig (thesis Table 2 plus the rigid steel-5mm reference).

    Attributes
    ----------
    name : str            e.g. ``"steel-2mm"``
    material : str        ``"steel"`` or ``"aluminium"``
    thickness_m : float   bar thickness in the bending direction (m)
    width_m : float       bar width (m)
    mass_kg : float       bar mass (kg)
    youngs_modulus_Pa : float
    density_kg_m3 : float
    damping_ratio : float modal damping ratio of the bending modes (-)
    rigid : bool          True: the bar is treated as rigid (no bending modes) — the steel-5mm reference
    n_modes : int         pinned-pinned bending modes used for a flexible bar, chosen by the convergence check
                          :func:`labrig.analysis.flexible.mode_convergence` (docs/model.md, "Number of modes")
    fitting_mass_A_kg, fitting_mass_B_kg : float | None
                          end fittings (bearing housing, journal, bolts) lumped at pin A and pin B (kg); None:
                          half of the listed mass minus the plain bar each (>= 0) — the hardware is the same at
                          both ends and the thesis gives only the total
    fitting_inertia_kg_m2 : float
                          each fitting's own inertia about its pin (kg·m²); default 0: a 45 g hub of 10 mm radius
                          has ~2e-6, under 0.1 % of I3
    """

    name: str
    material: str
    thickness_m: float
    width_m: float
    mass_kg: float
    youngs_modulus_Pa: float
    density_kg_m3: float
    damping_ratio: float = COUPLER_DAMPING_RATIO
    rigid: bool = False
    n_modes: int = 2
    fitting_mass_A_kg: float | None = None
    fitting_mass_B_kg: float | None = None
    fitting_inertia_kg_m2: float = 0.0

    @property
    def modes(self) -> int:
        """Bending modes the models use for this bar: 0 when rigid, else ``n_modes``."""
        return 0 if self.rigid else int(self.n_modes)

    @property
    def fittings_kg(self) -> tuple[float, float]:
        """(mass at A, mass at B) of the end fittings lumped at the pins (kg)."""
        half = 0.5 * max(self.fittings_mass_kg, 0.0)
        a = half if self.fitting_mass_A_kg is None else float(self.fitting_mass_A_kg)
        b = half if self.fitting_mass_B_kg is None else float(self.fitting_mass_B_kg)
        return a, b

    @property
    def bar_mass_kg(self) -> float:
        """Mass of the plain bar ``density * width * thickness * L3`` (L3 = 0.380 m), without end fittings (kg)."""
        return self.density_kg_m3 * self.width_m * self.thickness_m * DEFAULT_L3

    @property
    def fittings_mass_kg(self) -> float:
        """Listed mass minus plain-bar mass: hardware at the joints (journal, sleeve, bolts) (kg)."""
        return self.mass_kg - self.bar_mass_kg

    @property
    def second_moment_m4(self) -> float:
        """Area moment of inertia of the cross-section for in-plane bending, ``w t^3 / 12`` (m^4)."""
        return self.width_m * self.thickness_m**3 / 12.0

    @property
    def bending_stiffness_Nm2(self) -> float:
        """Flexural rigidity E·I (N·m²)."""
        return self.youngs_modulus_Pa * self.second_moment_m4


@dataclass(frozen=True)
class Spring:
    """Linear spring between coupler point B3 (b3 from A along AB) and follower point B4 (b4 from C along CB).

    k in N/m, free length s0 in m. The force is ``k (s - s0)`` along B3B4 for any length s (tension
    when s > s0, compression when s < s0: the thesis' linear law, Eq. 16).
    """

    b3: float
    b4: float
    k: float = SPRING_STIFFNESS_N_PER_M
    s0: float = SPRING_FREE_LENGTH_M


@dataclass(frozen=True)
class Mechanism:
    """Four-bar linkage O(crank pivot)-A-B-C(follower pivot).

    Link 1 is the ground O->C (length L1 at angle theta1), link 2 the crank O->A, link 3 the coupler
    A->B, link 4 the follower C->B. Angles are measured counter-clockwise from the x axis (rad).
    Gravity (``gravity`` = g in m/s², 0 = off: the thesis' own model has none) acts along ``gravity_angle``
    (rad from +x, default -π/2, i.e. -y).
    Centres of mass lie on the link lines: rg2 from O along OA, rg3 from A along AB, rg4 from C along CB.
    ``branch`` is ``"open"`` (sin(theta4 - theta3) > 0, the non-crossed quadrilateral) or ``"crossed"``.
    """

    L1: float = GROUND_LENGTH_M
    L2: float = CRANK_LENGTH_M
    L3: float = COUPLER_LENGTH_M
    L4: float = FOLLOWER_LENGTH_M
    theta1: float = GROUND_ANGLE_RAD
    m2: float = CRANK_MASS_KG
    m3: float = COUPLER_MASSES_KG[RIGID_COUPLER]
    m4: float = FOLLOWER_MASS_KG
    I2: float = CRANK_INERTIA_KG_M2
    I3: float = COUPLER_MASSES_KG[RIGID_COUPLER] * COUPLER_LENGTH_M**2 / 12.0  # uniform bar; not the printed I3
    I4: float = FOLLOWER_MASS_KG * FOLLOWER_LENGTH_M**2 / 12.0  # uniform bar; not the printed I4 (docs/model.md)
    rg2: float = CRANK_CG_FROM_O_M
    rg3: float = COUPLER_LENGTH_M / 2.0
    rg4: float = FOLLOWER_LENGTH_M / 2.0
    branch: str = "open"
    gravity: float = 0.0
    spring: Spring | None = None
    coupler: Coupler | None = None
    gravity_angle: float = GRAVITY_ANGLE_RAD

    @property
    def gravity_vector(self) -> "np.ndarray":  # noqa: F821 - numpy imported where used
        """g in the mechanism plane (m/s²): magnitude ``gravity`` along ``gravity_angle`` (rad, ccw from +x;
        -π/2 = -y, the plane vertical with the ground link OC horizontal)."""
        import numpy as np

        return self.gravity * np.array([math.cos(self.gravity_angle), math.sin(self.gravity_angle)])

    def with_params(self, **overrides: float) -> "Mechanism":
        """Return a copy with some fields replaced."""
        return replace(self, **overrides)


# --------------------------------------------------------------------------------------------------
# Couplers
# --------------------------------------------------------------------------------------------------
DEFAULT_L3 = COUPLER_LENGTH_M
DENSITY_STEEL_KG_M3 = DENSITY_KG_M3["steel"]
DENSITY_ALUMINIUM_KG_M3 = DENSITY_KG_M3["aluminium"]
E_STEEL_PA = YOUNGS_MODULUS_PA["steel"]
E_ALUMINIUM_PA = YOUNGS_MODULUS_PA["aluminium"]
DAMPING_RATIO = COUPLER_DAMPING_RATIO


def _make_coupler(name: str) -> Coupler:
    material = coupler_material(name)
    return Coupler(
        name=name,
        material=material,
        thickness_m=coupler_thickness_m(name),
        width_m=BAR_WIDTH_M,
        mass_kg=COUPLER_MASSES_KG[name],
        youngs_modulus_Pa=YOUNGS_MODULUS_PA[material],
        density_kg_m3=DENSITY_KG_M3[material],
        damping_ratio=COUPLER_DAMPING_RATIO,
        rigid=name == RIGID_COUPLER,
        n_modes=COUPLER_BENDING_MODES.get(name, 0),
    )


COUPLERS: dict[str, Coupler] = {name: _make_coupler(name) for name in COUPLER_NAMES}


def coupler_mass_properties(coupler: Coupler, L3: float, m3: float | None = None) -> tuple[float, float]:
    """Centre of mass and inertia of the coupler with its end fittings lumped at the pins.

    The bar (mass m3 minus the fittings, uniform over L3) plus point masses at A and B, each with its own
    inertia ``fitting_inertia_kg_m2``. Returns (rg3 from A along AB in m, I3 about the centre of mass in kg·m²).
    """
    m3 = coupler.mass_kg if m3 is None else m3
    ma, mb = coupler.fittings_kg
    m_bar = m3 - ma - mb
    if m_bar < 0:
        raise UsageError(f"coupler {coupler.name}: fittings ({ma + mb:.3g} kg) exceed its mass {m3:.3g} kg")
    if m3 <= 0:
        return L3 / 2.0, 0.0
    rg3 = (0.5 * m_bar * L3 + mb * L3) / m3
    i3 = (m_bar * L3**2 / 12.0 + m_bar * (0.5 * L3 - rg3) ** 2 + ma * rg3**2 + mb * (L3 - rg3) ** 2
          + 2.0 * coupler.fitting_inertia_kg_m2)
    return rg3, i3

#: Thesis Table 1 inertias as printed (kg·m²); see check_consistency and docs/model.md.
THESIS_PRINTED_I3 = THESIS_PRINTED_I3_KG_M2
THESIS_PRINTED_I4 = THESIS_PRINTED_I4_KG_M2

#: The spring attachments discussed in thesis section 3.6 (m).
THESIS_OPTIMUM_SPRING = Spring(b3=SPRING_OPTIMUM_B3_M, b4=SPRING_OPTIMUM_B4_M)


def mid_link_spring(mech: "Mechanism | None" = None, k: float = SPRING_STIFFNESS_N_PER_M,
                    s0: float = SPRING_FREE_LENGTH_M) -> Spring:
    """The thesis' 'spring in the middle of the two links' (curve 2 of Figs 16-17)."""
    mech = mech or Mechanism()
    return Spring(b3=mech.L3 / 2.0, b4=mech.L4 / 2.0, k=k, s0=s0)


def rig_mechanism(coupler: str = DEFAULT_COUPLER, identified: bool = False, **overrides: Any) -> Mechanism:
    """The rig's mechanism: :func:`default_mechanism` with the rig's gravity in the mechanism plane
    (labrig.rig.GRAVITY_M_S2 along GRAVITY_ANGLE_RAD from the ground line, or the identified values of
    labrig.rig.IDENTIFIED_RIG when ``identified``)."""
    g, ga = ((IDENTIFIED_RIG["gravity_m_s2"], IDENTIFIED_RIG["gravity_angle_rad"]) if identified
             else (GRAVITY_M_S2, GRAVITY_ANGLE_RAD))
    ov = {"g": g, "gravity_angle": ga + overrides.get("theta1", 0.0)}
    ov.update(overrides)
    return default_mechanism(coupler, **ov)


def mirrored(mech: Mechanism) -> Mechanism:
    """The mirror image of ``mech`` in its x axis: ground angle and gravity direction negated, branch label
    swapped (sin(theta4 - theta3) changes sign). Driving ``mech`` clockwise is driving its mirror image
    counter-clockwise, with every angle negated (theta_cw(t) = -theta_mirror(t))."""
    return replace(mech, theta1=-mech.theta1, gravity_angle=-mech.gravity_angle,
                   branch="crossed" if mech.branch == "open" else "open")


def with_follower_mass(mech: Mechanism, mass_kg: float, distance_from_C_m: float) -> Mechanism:
    """``mech`` with a point mass (an accelerometer and its mount, kg) on the follower at ``distance_from_C_m``
    from C: m4, rg4 and I4 (about the new centre of mass) updated."""
    if mass_kg < 0 or not math.isfinite(mass_kg):
        raise UsageError(f"the added follower mass must be >= 0 kg, got {mass_kg}")
    if mass_kg == 0:
        return mech
    m4 = mech.m4 + mass_kg
    rg4 = (mech.m4 * mech.rg4 + mass_kg * distance_from_C_m) / m4
    i4 = mech.I4 + mech.m4 * (mech.rg4 - rg4) ** 2 + mass_kg * (distance_from_C_m - rg4) ** 2
    return replace(mech, m4=m4, rg4=rg4, I4=i4)


# --------------------------------------------------------------------------------------------------
# Building a mechanism
# --------------------------------------------------------------------------------------------------
_MECH_FLOATS = {f.name for f in fields(Mechanism) if f.type in ("float", float)}
_COUPLER_FLOATS = {"thickness_m", "width_m", "mass_kg", "youngs_modulus_Pa", "density_kg_m3", "damping_ratio",
                   "fitting_mass_A_kg", "fitting_mass_B_kg", "fitting_inertia_kg_m2"}
_SPRING_FLOATS = {"b3", "b4", "k", "s0"}
_ALIASES = {"g": "gravity", "theta1_deg": "theta1_deg", "gravity_angle_deg": "gravity_angle_deg"}
_BOOLS = {"thesis_printed_inertias", "uniform_coupler"}
_STRINGS = {"branch", "coupler"}
KNOWN_PARAMS = sorted(_MECH_FLOATS | _COUPLER_FLOATS | _SPRING_FLOATS | _BOOLS | _STRINGS
                      | {"g", "theta1_deg", "gravity_angle_deg"})
BRANCHES = ("open", "crossed")


def default_mechanism(coupler: str = DEFAULT_COUPLER, **overrides: Any) -> Mechanism:
    """The rig's mechanism with the given coupler bar.

    Parameters
    ----------
    coupler : str
        Key of :data:`COUPLERS`. The coupler mass sets m3 and, unless given, I3 = m3 L3²/12 (uniform bar).
    **overrides
        Any float field of :class:`Mechanism` (L1..L4, theta1, m2..m4, I2..I4, rg2..rg4, gravity),
        ``g`` (alias of gravity), ``theta1_deg``, ``branch``; coupler fields (thickness_m, width_m, mass_kg,
        youngs_modulus_Pa, density_kg_m3, damping_ratio); spring fields b3, b4, k, s0 (b3 and b4 together
        attach a spring; k/s0 alone modify it); ``thesis_printed_inertias=True`` uses Table 1's printed
        I3 = 35e-3 and I4 = 6e-3 kg·m²; ``uniform_coupler=True`` the uniform bar I3 = m3 L3²/12, rg3 = L3/2.
        By default rg3 and I3 come from :func:`coupler_mass_properties` (the bar plus its end fittings lumped
        at the pins). I4 defaults to m4 L4²/12 and rg4 to L4/2 (after length overrides). Coupler fields
        also take ``fitting_mass_A_kg``, ``fitting_mass_B_kg``, ``fitting_inertia_kg_m2``.

    Raises
    ------
    UsageError
        Unknown coupler, unknown parameter name or bad value.
    """
    ov = dict(overrides)
    if "coupler" in ov:
        coupler = ov.pop("coupler")
    if coupler not in COUPLERS:
        raise UsageError(f"unknown coupler {coupler!r}; choose one of {', '.join(COUPLERS)}")
    for alias, target in (("g", "gravity"),):
        if alias in ov:
            ov[target] = ov.pop(alias)
    if "theta1_deg" in ov:
        ov["theta1"] = math.radians(float(ov.pop("theta1_deg")))
    if "gravity_angle_deg" in ov:
        ov["gravity_angle"] = math.radians(float(ov.pop("gravity_angle_deg")))
    unknown = set(ov) - (_MECH_FLOATS | _COUPLER_FLOATS | _SPRING_FLOATS | _BOOLS | {"branch", "spring"})
    if unknown:
        raise UsageError(f"unknown mechanism parameter(s) {', '.join(sorted(unknown))}; "
                         f"known: {', '.join(KNOWN_PARAMS)}")
    cpl = COUPLERS[coupler]
    cpl_ov = {k: float(ov.pop(k)) for k in list(ov) if k in _COUPLER_FLOATS}
    if cpl_ov:
        cpl = replace(cpl, **cpl_ov)
    printed = bool(ov.pop("thesis_printed_inertias", False))
    uniform = bool(ov.pop("uniform_coupler", False))
    spring_ov = {k: float(ov.pop(k)) for k in list(ov) if k in _SPRING_FLOATS}
    spring = ov.pop("spring", None)
    if spring_ov:
        if spring is None and not {"b3", "b4"} <= spring_ov.keys():
            raise UsageError("a spring needs both b3 and b4 (attachment distances in m), e.g. b3=0.19 b4=0.128")
        spring = replace(spring, **spring_ov) if spring is not None else Spring(**spring_ov)
    branch = ov.pop("branch", "open")
    if branch not in BRANCHES:
        raise UsageError(f"branch must be 'open' or 'crossed', not {branch!r}")
    vals = {k: float(v) for k, v in ov.items()}
    L3 = vals.get("L3", DEFAULT_L3)
    L4 = vals.get("L4", Mechanism.L4)
    m3 = vals.get("m3", cpl.mass_kg)
    m4 = vals.get("m4", Mechanism.m4)
    vals.setdefault("m3", m3)
    if printed or uniform:
        rg3, i3 = L3 / 2.0, (THESIS_PRINTED_I3 if printed else m3 * L3**2 / 12.0)
    else:
        rg3, i3 = coupler_mass_properties(cpl, L3, m3)
    vals.setdefault("I3", i3)
    vals.setdefault("I4", THESIS_PRINTED_I4 if printed else m4 * L4**2 / 12.0)
    vals.setdefault("rg3", rg3)
    vals.setdefault("rg4", L4 / 2.0)
    mech = Mechanism(branch=branch, spring=spring, coupler=cpl, **vals)
    _validate(mech)
    return mech


def _validate(mech: Mechanism) -> None:
    for name in ("L1", "L2", "L3", "L4"):
        v = getattr(mech, name)
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"{name} must be a positive length in m, got {v}")
    for name in ("m2", "m3", "m4", "I2", "I3", "I4"):
        v = getattr(mech, name)
        if not (math.isfinite(v) and v >= 0):
            raise UsageError(f"{name} must be >= 0, got {v}")
    for name in ("theta1", "rg2", "rg3", "rg4", "gravity", "gravity_angle"):
        if not math.isfinite(getattr(mech, name)):
            raise UsageError(f"{name} must be finite")
    if mech.spring is not None:
        s = mech.spring
        if s.k < 0 or s.s0 < 0 or not all(math.isfinite(x) for x in (s.b3, s.b4, s.k, s.s0)):
            raise UsageError(f"spring needs finite b3, b4 and k >= 0, s0 >= 0, got {s}")


def _convert(name: str, raw: Any) -> Any:
    key = _ALIASES.get(name, name)
    if key in _STRINGS:
        val = str(raw).strip()
        if key == "branch" and val not in BRANCHES:
            raise UsageError(f"branch must be 'open' or 'crossed', not {val!r}")
        if key == "coupler" and val not in COUPLERS:
            raise UsageError(f"unknown coupler {val!r}; choose one of {', '.join(COUPLERS)}")
        return val
    if key in _BOOLS:
        if isinstance(raw, bool):
            return raw
        sval = str(raw).strip().lower()
        if sval in ("1", "true", "yes", "on"):
            return True
        if sval in ("0", "false", "no", "off"):
            return False
        raise UsageError(f"{name} must be true or false, not {raw!r}")
    if isinstance(raw, bool):
        raise UsageError(f"{name} must be a number, not {raw!r}")
    try:
        val = float(raw)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, not {raw!r}") from None
    if not math.isfinite(val):
        raise UsageError(f"{name} must be finite, not {raw!r}")
    return val


def parse_params(items: list[str] | dict | None) -> dict:
    """Turn ``["I3=3.4e-3", "g=9.81", "branch=crossed"]`` (or a dict) into overrides for :func:`default_mechanism`.

    ``g`` is an alias of ``gravity``. Values are converted (floats, booleans for
    ``thesis_printed_inertias``, strings for ``branch``/``coupler``).

    Raises
    ------
    UsageError
        Item without ``=``, unknown name or a value that does not convert.
    """
    if items is None:
        return {}
    pairs: list[tuple[str, Any]] = []
    if isinstance(items, dict):
        pairs = list(items.items())
    else:
        for item in items:
            if "=" not in item:
                raise UsageError(f"parameter {item!r} must look like NAME=VALUE, e.g. I3=3.4e-3")
            name, _, value = item.partition("=")
            pairs.append((name.strip(), value.strip()))
    out: dict[str, Any] = {}
    for name, raw in pairs:
        if name not in KNOWN_PARAMS:
            raise UsageError(f"unknown parameter {name!r}; known: {', '.join(KNOWN_PARAMS)}")
        key = _ALIASES.get(name, name)
        out[key] = _convert(name, raw)
    return out


def load_params_toml(path: str | Path) -> dict:
    """Read mechanism overrides from a TOML file (flat table, or a ``[mechanism]`` table; same names as --param).

    Raises
    ------
    UsageError
        Missing/unreadable file, bad TOML, unknown name or bad value.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"parameter file {p} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read parameter file {p}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"parameter file {p} is not valid TOML: {exc}") from None
    if "mechanism" in data and isinstance(data["mechanism"], dict):
        data = data["mechanism"]
    nested = [k for k, v in data.items() if isinstance(v, dict)]
    if nested:
        raise UsageError(f"parameter file {p}: unexpected table(s) {', '.join(nested)}; use NAME = VALUE lines")
    return parse_params(data)


def check_consistency(mech: Mechanism, rel_tol: float = 0.25) -> list[str]:
    """Physical plausibility warnings for a mechanism (empty list = nothing suspicious).

    Checks each link inertia against the slender uniform bar ``m L²/12`` (a bar of the given mass and
    length cannot have much more, unless mass is concentrated far from its centre; more than
    ``m (L/2)²`` — all mass at the ends — is impossible), centres of mass within the link, Grashof
    crank-rocker type, and the coupler mass against its listed dimensions.
    """
    warnings: list[str] = []
    for i, (m, L, I) in enumerate(((mech.m3, mech.L3, mech.I3), (mech.m4, mech.L4, mech.I4)), start=3):
        if m <= 0:
            continue
        uniform = m * L**2 / 12.0
        ends = m * L**2 / 4.0
        ref, what = uniform, "the uniform bar m L²/12"
        if i == 3 and mech.coupler is not None:
            try:
                ref = coupler_mass_properties(mech.coupler, L, m)[1]
                what = f"the {mech.coupler.name} bar with its fittings at the pins"
            except UsageError:
                pass
        if I > ends * (1 + 1e-9):
            warnings.append(f"I{i}={I:.3g} kg·m² is impossible for a {m:.3g} kg, {L:.3g} m link: even with all mass "
                            f"at the ends I <= m L²/4 = {ends:.3g} (uniform bar m L²/12 = {uniform:.3g})")
        elif abs(I - ref) > rel_tol * ref and abs(I - uniform) > rel_tol * uniform:
            warnings.append(f"I{i}={I:.3g} kg·m² differs by {100 * (I / ref - 1):+.0f} % from {what} "
                            f"({ref:.3g}) for m{i}={m:.3g} kg, L{i}={L:.3g} m")
    for i, (rg, L) in enumerate(((mech.rg2, mech.L2), (mech.rg3, mech.L3), (mech.rg4, mech.L4)), start=2):
        if not (-1e-12 <= rg <= L + 1e-12):
            warnings.append(f"rg{i}={rg:.3g} m lies outside link {i} (0..{L:.3g} m)")
    lengths = sorted((mech.L1, mech.L2, mech.L3, mech.L4))
    if lengths[0] + lengths[3] > lengths[1] + lengths[2]:
        warnings.append("non-Grashof linkage: no link can rotate fully, the crank cannot turn a full revolution")
    elif min(lengths) != mech.L2:
        warnings.append("the crank L2 is not the shortest link: not a crank-rocker")
    c = mech.coupler
    if c is not None:
        if abs(mech.m3 - c.mass_kg) > 1e-9:
            warnings.append(f"m3={mech.m3:.3g} kg differs from the mass of coupler {c.name} ({c.mass_kg:.3g} kg)")
        if c.fittings_mass_kg < -0.05 * c.mass_kg:
            warnings.append(f"coupler {c.name}: listed mass {c.mass_kg:.3g} kg is below the plain-bar mass "
                            f"{c.bar_mass_kg:.3g} kg for width {c.width_m * 1e3:.3g} mm")
    return warnings


__all__ = [
    "Coupler", "Spring", "Mechanism", "COUPLERS", "COUPLER_MASSES_KG", "THESIS_PRINTED_I3", "THESIS_PRINTED_I4",
    "THESIS_OPTIMUM_SPRING", "mid_link_spring", "default_mechanism", "parse_params", "load_params_toml",
    "check_consistency", "KNOWN_PARAMS", "BRANCHES", "ModelError", "coupler_mass_properties",
    "mirrored", "with_follower_mass", "rig_mechanism",
]
