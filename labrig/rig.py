"""The rig's facts, in one place: sample clock, nominal conditions, couplers, drive, sensor geometry.

Everything else in labrig takes these values from here; nothing else writes them out again.
This module is the bottom floor of the package: it imports nothing of labrig but
:mod:`labrig.errors`.

The test conditions of a run are a frozen :class:`Conditions`, validated once, when it is built,
with one set of rules — whether the values came from the command line, a ``rig.toml``, a
``sim://`` URL or a session file.

>>> c = Conditions(speed_rpm=415, clearance_mm=0.5, coupler="aluminium-4mm")
>>> round(c.crank_rad_s, 3), c.radial_clearance_m
(43.459, 0.00025)
>>> Conditions(speed_rpm=-1)
Traceback (most recent call last):
    ...
labrig.errors.ConfigError: speed must be a crank speed in rpm between 0 and 2000, got -1
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from labrig.errors import ConfigError

# ----------------------------------------------------------------------------- the sample clock
#: One sample clock for every channel: 244 µs exactly (thesis §3.5: 4098 samples in 1 s, t_s = 0.244 ms).
SAMPLE_PERIOD_NS: int = 244_000
SAMPLE_PERIOD_S: float = SAMPLE_PERIOD_NS * 1e-9
SAMPLE_RATE_HZ: float = 1.0 / SAMPLE_PERIOD_S

# ----------------------------------------------------------------------------- nominal conditions
#: Crank speeds of the thesis' experiments (rpm).
NOMINAL_SPEEDS_RPM: tuple[float, ...] = (277.0, 415.0, 554.0)
#: Diametral clearances of joint B in the thesis' experiments (sleeve minus journal diameter, mm).
CLEARANCES_MM: tuple[float, ...] = (0.0, 0.5, 1.0)
#: The coupler bars of the rig; ``steel-5mm`` is the rigid reference.
COUPLER_NAMES: tuple[str, ...] = ("steel-5mm", "aluminium-4mm", "aluminium-3mm", "steel-2mm", "steel-1.5mm")
RIGID_COUPLER: str = "steel-5mm"

DEFAULT_SPEED_RPM: float = NOMINAL_SPEEDS_RPM[0]
DEFAULT_CLEARANCE_MM: float = 1.0
DEFAULT_COUPLER: str = RIGID_COUPLER
DEFAULT_DURATION_S: float = 1.0

#: Limits of what the rig can have (the motor reaches 2700 rpm, the crank a third of it; 2 mm is twice
#: the largest clearance of the thesis).
MAX_SPEED_RPM: float = 2000.0
MAX_CLEARANCE_MM: float = 2.0

# ----------------------------------------------------------------------------- couplers
#: Bar width: 3/4 in. The rigid reference steel-5mm bar, 0.380 m x 5 mm x 19.05 mm of steel, weighs
#: 7850 * 0.38 * 0.005 * 0.01905 = 0.2843 kg, which is Table 1's m3 = 0.284 kg (docs/model.md).
BAR_WIDTH_M: float = 0.01905
DENSITY_KG_M3: dict[str, float] = {"steel": 7850.0, "aluminium": 2700.0}  # AISI 1018/1020, 6061-T6 (handbook)
YOUNGS_MODULUS_PA: dict[str, float] = {"steel": 207e9, "aluminium": 69e9}  # thesis Table 2
#: Modal damping ratio of the bending modes: a pinned/bolted metal bar is dominated by joint friction
#: (material loss factors of steel/aluminium are 1e-4..1e-3); 1-3 % is the usual range, 2 % chosen.
COUPLER_DAMPING_RATIO: float = 0.02
# Table 2 of the thesis is garbled. Mapping chosen (docs/model.md, "Coupler masses"): with equal width,
# length and end hardware the mass must rise with the areal density rho*t:
#   Al-3 (8.1 kg/m²) < Al-4 (10.8) < steel-1.5 (11.8) < steel-2 (15.7)  ->  0.144 < 0.163 < 0.175 < 0.201.
# This makes the hardware mass (listed minus plain bar) 85..90 g for all four bars; the alternative
# (Al-4 0.175, steel-1.5 0.163) would give 78..97 g and a 4 mm aluminium bar heavier than a 1.5 mm steel one.
COUPLER_MASSES_KG: dict[str, float] = {
    "steel-5mm": 0.284,
    "aluminium-4mm": 0.163,
    "aluminium-3mm": 0.144,
    "steel-2mm": 0.201,
    "steel-1.5mm": 0.175,
}


def coupler_material(coupler: str) -> str:
    """Material of a coupler bar, from its name.

    >>> coupler_material("aluminium-3mm")
    'aluminium'
    """
    return coupler.split("-")[0]


def coupler_thickness_m(coupler: str) -> float:
    """Thickness of a coupler bar (m), from its name.

    >>> coupler_thickness_m("steel-1.5mm")
    0.0015
    """
    return float(coupler.split("-")[1].removesuffix("mm")) * 1e-3


#: Bending modes of the flexible bars, chosen by the convergence check
#: labrig.analysis.model.response.mode_convergence (every peak within 3 % of the 8-mode value) (docs/model.md, "Number of modes"; re-run by
#: tests/test_flexible.py). The rigid reference bar has none.
COUPLER_BENDING_MODES: dict[str, int] = {"aluminium-4mm": 3, "aluminium-3mm": 3, "steel-2mm": 3, "steel-1.5mm": 3}
#: End fittings (bearing housing at A, journal at B, bolts): the thesis gives only each coupler's total mass.
#: Default: the listed mass minus the plain bar (85-90 g for the four flexible bars, ~0 for steel-5mm, whose
#: Table 1 mass is the plain bar's), half lumped at each pin — the same hardware at both ends. Their own
#: inertia about the pins is left out: a 45 g hub of 10 mm radius has ~2e-6 kg·m², < 0.1 % of I3.
COUPLER_FITTINGS_SPLIT_AT_A: float = 0.5

# ----------------------------------------------------------------------------- the linkage (thesis Table 1)
# The four-bar O (crank pivot) - A - B - C (follower pivot); the model (labrig.analysis.model.mechanism) reads
# every length, mass and inertia below and writes none of them again. Coupler masses: COUPLER_MASSES_KG.
#: Ground link O->C (m) and its angle from the x axis (rad).
GROUND_LENGTH_M: float = 0.410
GROUND_ANGLE_RAD: float = 0.0
#: Crank O->A (m).
CRANK_LENGTH_M: float = 0.100
#: Coupler A->B (m), every bar (the couplers differ in material and thickness only).
COUPLER_LENGTH_M: float = 0.380
#: Follower C->B (m).
FOLLOWER_LENGTH_M: float = 0.256
#: Crank mass (kg), its inertia about its centre of mass (kg·m²) and the centre's distance from O (m; 0: the
#: crank is balanced about its pivot).
CRANK_MASS_KG: float = 1.0
CRANK_INERTIA_KG_M2: float = 0.0023
CRANK_CG_FROM_O_M: float = 0.0
#: Follower mass (kg); its inertia is the uniform bar's m L²/12 and its centre of mass at L/2.
FOLLOWER_MASS_KG: float = 0.106
#: Table 1's coupler and follower inertias as printed (kg·m²); a 0.284 kg, 0.38 m bar cannot have the first
#: (docs/model.md), so the model uses them only on request (``thesis_printed_inertias``).
THESIS_PRINTED_I3_KG_M2: float = 35e-3
THESIS_PRINTED_I4_KG_M2: float = 6e-3
#: The spring of thesis §3.6 (linear law, Eq. 16): stiffness (N/m), free length (m), and the optimum
#: attachments b3 from A along AB and b4 from C along CB (m).
SPRING_STIFFNESS_N_PER_M: float = 279.0
SPRING_FREE_LENGTH_M: float = 0.110
SPRING_OPTIMUM_B3_M: float = 0.362
SPRING_OPTIMUM_B4_M: float = 0.031

# ----------------------------------------------------------------------------- what the thesis leaves open
# Each fact below moves the model's answer; the thesis does not state it. Default and reason beside it;
# docs/model.md ("Rig facts the thesis leaves open") lists what each does to the peaks.
# Defaults: the thesis' own model (§3.2: no gravity, crank angle increasing counter-clockwise). The set
# identified against all the thesis' acceleration points (docs/model.md §D9) is IDENTIFIED_RIG below.
#: Gravity in the mechanism plane (m/s²). Default 0: the thesis' own model applies "only inertia forces and
#: the input torque" (§3.2) and does not say whether the mechanism plane is vertical.
GRAVITY_M_S2: float = 0.0
#: Direction of gravity in the mechanism plane when it is on (rad from the ground line O->C, ccw, in the
#: frame where the crank angle is measured): -π/2 = perpendicular to OC, the rig standing with its ground link
#: horizontal below the links (as drawn, Fig. 12).
GRAVITY_ANGLE_RAD: float = -math.pi / 2
#: Crank direction of rotation: +1 counter-clockwise (the thesis' angle convention: Figs 5-9 plot the
#: kinematics for an increasing crank angle), -1 clockwise.
CRANK_DIRECTION: int = 1
#: The link that carries the journal at joint B: "coupler" (the bars are the exchangeable parts; the thesis'
#: Fig. 3 shows the journal centre relative to the sleeve without naming the links) or "follower".
JOURNAL_ON: str = "coupler"
#: Accelerometer and mount added to the follower at the sensor (kg). Default 0: Table 1's m4 = 0.106 kg is
#: taken as the follower as run (the thesis names no sensor model or mass).
ACCEL_MASS_KG: float = 0.0
#: Tilt of the accelerometer axis from the follower normal toward C (rad). Default 0: mounted flat on the
#: follower, measuring perpendicular to it (thesis §5.1: "attached to the follower link near the joint").
ACCEL_TILT_RAD: float = 0.0
#: The DAQ's anti-alias bandwidth (Hz). Default 0.4 x the sample rate (1639 Hz): the usual cut-off of a
#: sampling card; the thesis gives the sample period (0.244 ms) only.
DAQ_BANDWIDTH_HZ: float = 0.4 * SAMPLE_RATE_HZ
#: Phase of the measurement chain's low-pass (accelerometer and anti-alias stage): "minimum", the chain's gain
#: with its minimum phase — a physical chain is causal (it cannot ring before the contact that excites it), and
#: an analogue anti-alias filter (all poles and zeros in the left half plane) is minimum phase. The identified
#: rig's devices and impacts use it (docs/model.md §D12); the pre-identification model keeps the zero-phase
#: chain its contact law was calibrated through, and the identification fitted its bandwidth through (§D9).
DAQ_CHAIN_PHASE: str = "minimum"
#: Contact law of joint B as calibrated before the identification (one point: steel-5mm, 277 rpm, 1 mm, with the
#: coupler then modelled flexible): Coulomb friction and restitution of the Flores law.
CONTACT_FRICTION: float = 0.33
CONTACT_RESTITUTION: float = 0.5

#: The rig as identified (docs/model.md §D9, labrig.analysis.model.identify): one parameter set fitted to all
#: 14 acceleration points of the thesis at once (objective: mean squared log ratio, 0.009; every point within
#: -11 % / +22 %, the thesis' ordering kept). What it says about the open facts:
#: * gravity acts in the mechanism plane (the plane is vertical): without it no friction/restitution/bandwidth
#:   brings every point within ±30 % (best worst-point ratio 1.40);
#: * gravity at +π/2 from the ground line in the crank-angle frame (from the ground line toward the coupler
#:   side), crank clockwise, journal on the coupler: the next combinations (journal on the follower; crank
#:   counter-clockwise with the journal on the follower) fit 1.7-2.4x worse and touch 1.3 on their worst point;
#:   gravity at -π/2 fits 6-13x worse and breaks the thesis' ordering;
#: * friction 0.05 (a greased pin; dry steel 0.3-0.4 fits 2.6x worse), restitution 0.9 (0.7-0.95 within 1.5x:
#:   weakly determined), DAQ bandwidth 900 Hz (800-1000 Hz within 1.3x).
IDENTIFIED_RIG: dict[str, Any] = {
    "gravity_m_s2": 9.81, "gravity_angle_rad": math.pi / 2, "direction": -1, "journal_on": "coupler",
    "friction": 0.05, "restitution": 0.9, "bandwidth_hz": 900.0, "accel_mass_kg": 0.0,
}

# ----------------------------------------------------------------------------- drive
#: Motor rpm / crank rpm (thesis §3.5).
PULLEY_RATIO: float = 3.0
#: Flywheel on the crank shaft (kg·m², thesis §3.5).
FLYWHEEL_KG_M2: float = 0.026
#: DC motor (thesis §3.5: 500 W, 24 V, 2700 rpm permanent-magnet motor): Kt = Ke = 24 V / 2700 rpm.
MOTOR_TORQUE_CONSTANT_NM_A: float = 24.0 / (2700.0 * 2.0 * math.pi / 60.0)
#: Rotor inertia (kg·m²). Not in the thesis; an assumption for a 500 W PM motor of this size. Reflected to
#: the crank it is 9 x 3e-4 = 2.7e-3 kg·m², a tenth of the flywheel's 0.026.
MOTOR_ROTOR_INERTIA_KG_M2: float = 3.0e-4
#: Armature resistance (ohm): an assumption (not in the thesis).
MOTOR_RESISTANCE_OHM: float = 0.1
#: Current drawn by friction and windage with the mechanism idle (A): an assumption.
MOTOR_NO_LOAD_CURRENT_A: float = 1.2

# ----------------------------------------------------------------------------- sensors
#: The accelerometer sits on the follower this far from joint B toward C (m).
ACCEL_SENSOR_DISTANCE_M: float = 0.020


# ----------------------------------------------------------------------------- unit conversions
def rpm_to_rad_s(speed_rpm: Any) -> Any:
    """Angular speed: rpm → rad/s (scalars or numpy arrays).

    >>> round(rpm_to_rad_s(60.0), 6)
    6.283185
    """
    return speed_rpm * (2.0 * math.pi / 60.0)


def rad_s_to_rpm(omega_rad_s: Any) -> Any:
    """Angular speed: rad/s → rpm (scalars or numpy arrays).

    >>> rad_s_to_rpm(2 * math.pi)
    60.0
    """
    return omega_rad_s * (60.0 / (2.0 * math.pi))


def radial_clearance_m(clearance_mm: float) -> float:
    """Radial clearance (m) of a diametral clearance (sleeve minus journal diameter, mm).

    >>> radial_clearance_m(1.0)
    0.0005
    """
    return float(clearance_mm) * 0.5e-3


def revolution_period_s(speed_rpm: float) -> float:
    """Time of one crank revolution (s).

    >>> revolution_period_s(600.0)
    0.1
    """
    return 60.0 / float(speed_rpm)


# ----------------------------------------------------------------------------- conditions
def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def shown(value: Any, limit: int = 24) -> str:
    """A value as an error message shows it: its repr, cut to ``limit`` characters (a 5001-digit integer
    or a megabyte of text stays one short line; Python refuses ``repr`` of an int over 4300 digits).

    >>> shown(1.5), shown("fast"), shown(10**5000)
    ('1.5', "'fast'", 'an integer of 5001 digits')
    """
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        n = abs(value)
        digits = int(n.bit_length() * 0.30102999566398119)  # log10(2): exact up to one digit, then corrected
        while 10**digits <= n:
            digits += 1
        while digits > 1 and 10 ** (digits - 1) > n:
            digits -= 1
        return f"an integer of {digits} digits"
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def clip(text: str, limit: int = 80) -> str:
    """Text for a message prefix (a URL, a file name), cut to ``limit`` characters.

    >>> clip("sim://rig?speed=" + "9" * 100, 20)
    'sim://rig?speed=9999... (116 characters)'
    """
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def in_range(value: Any, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> bool:
    """True if ``value`` is a real number (not a bool), finite, and within [lo, hi] (ends open as asked).

    Works for Python integers of any size (no float conversion before the comparison).

    >>> in_range(5, 0, 10), in_range(float("nan"), 0, 10), in_range(10**5000, 0, 10), in_range(0, 0, 1, lo_open=True)
    (True, False, False, False)
    """
    if not _is_number(value) and not (hasattr(value, "dtype") and getattr(value, "shape", None) == ()):
        return False
    try:
        if isinstance(value, float) or hasattr(value, "dtype"):
            if not math.isfinite(float(value)):
                return False
        above = value > lo if lo_open else value >= lo
        below = value < hi if hi_open else value <= hi
        return bool(above and below)
    except (TypeError, ValueError, OverflowError):
        return False


def check_number(value: Any, what: str, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
                 unit: str = "", where: str = "", integer: bool = False) -> Any:
    """``value`` if it is a finite number in range, else UsageError (exit 2) naming the rule, in one line.

    The one check behind every number labrig takes from a person (options, files, URLs).

    >>> check_number(2.0, "duration", 0, 1e6, lo_open=True, unit="s")
    2.0
    >>> check_number(float("inf"), "duration", 0, 1e6, lo_open=True, unit="s", where="--duration")
    Traceback (most recent call last):
        ...
    labrig.errors.UsageError: --duration: duration must be a finite number of s, 0 < value <= 1e+06, got inf
    """
    from labrig.errors import UsageError

    ok = in_range(value, lo, hi, lo_open=lo_open, hi_open=hi_open)
    if ok and integer and not (isinstance(value, int) or float(value).is_integer()):
        ok = False
    if not ok:
        low, high = ("<" if lo_open else "<="), ("<" if hi_open else "<=")
        kind = "a whole number" if integer else "a finite number"
        prefix = f"{where}: " if where else ""
        raise UsageError(f"{prefix}{what} must be {kind}{' of ' + unit if unit else ''}, {lo:g} {low} value {high} {hi:g}, "
                         f"got {shown(value)}")
    return int(value) if integer else value


def check_speed_rpm(speed_rpm: Any) -> float:
    """The crank speed as a float, or ConfigError (exit 2) naming the rule."""
    if not in_range(speed_rpm, 0, MAX_SPEED_RPM, lo_open=True):
        raise ConfigError(f"speed must be a crank speed in rpm between 0 and {MAX_SPEED_RPM:g}, got {shown(speed_rpm)}")
    return float(speed_rpm)


def check_clearance_mm(clearance_mm: Any) -> float:
    """The diametral clearance as a float, or ConfigError (exit 2) naming the rule."""
    if not in_range(clearance_mm, 0, MAX_CLEARANCE_MM):
        raise ConfigError(f"clearance must be 0..{MAX_CLEARANCE_MM:g} mm (sleeve minus journal diameter), "
                          f"got {shown(clearance_mm)}")
    return float(clearance_mm)


def check_coupler(coupler: Any) -> str:
    """The coupler name, or ConfigError (exit 2) listing the couplers."""
    if not isinstance(coupler, str) or coupler not in COUPLER_NAMES:
        raise ConfigError(f"unknown coupler {shown(coupler)}; choose one of {', '.join(COUPLER_NAMES)}")
    return coupler


def number_from_text(text: Any) -> Any:
    """A number typed as text (a command-line option, a URL query value) as int or float; anything that is
    not a number comes back unchanged, so that the caller's check names it as given.

    >>> number_from_text("415"), number_from_text("0.5"), number_from_text("fast"), number_from_text(2.0)
    (415, 0.5, 'fast', 2.0)
    """
    if not isinstance(text, str):
        return text
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        if t.lstrip("+-").isdigit() and t.lstrip("+-").isascii():  # more digits than int() converts (4300)
            import decimal

            return int(decimal.Decimal(t))
    # not an integer: try a float
    try:
        number = float(t)
    except ValueError:
        return text
    # "1e999" or a 5001-digit number overflow to inf: keep the text, so that the message shows what was typed
    return number if math.isfinite(number) or t.lower().lstrip("+-") in ("inf", "infinity", "nan") else text


#: Field names of :class:`Conditions`, and the session / rig.toml keys that hold them.
CONDITION_FIELDS: tuple[str, ...] = ("speed_rpm", "clearance_mm", "coupler")


@dataclass(frozen=True)
class Conditions:
    """The test conditions of one run, validated when built.

    Parameters
    ----------
    speed_rpm : float
        Nominal crank speed (rpm), 0 < speed <= :data:`MAX_SPEED_RPM`.
    clearance_mm : float
        Diametral clearance of joint B (sleeve minus journal diameter, mm), 0 ..:data:`MAX_CLEARANCE_MM`.
    coupler : str
        One of :data:`COUPLER_NAMES`.

    Every field may be ``None`` ("unknown": a recording from a real port whose conditions nobody gave)
    only in conditions made by :meth:`unknown` or read back by :meth:`from_record`; ``known`` says
    whether all three are there.

    Raises
    ------
    ConfigError
        A value the rig cannot have (one line naming the rule).  :meth:`checked` prefixes the message
        with where the value came from.

    Examples
    --------
    >>> Conditions().speed_rpm
    277.0
    >>> Conditions.checked(speed_rpm=5000, where="rig.toml")
    Traceback (most recent call last):
        ...
    labrig.errors.ConfigError: rig.toml: speed must be a crank speed in rpm between 0 and 2000, got 5000
    >>> Conditions.from_text(where="--speed", speed_rpm="fast")
    Traceback (most recent call last):
        ...
    labrig.errors.ConfigError: --speed: speed must be a crank speed in rpm between 0 and 2000, got 'fast'
    >>> Conditions.unknown().known, Conditions.unknown().as_dict()["speed_rpm"]
    (False, None)
    """

    speed_rpm: float | None = DEFAULT_SPEED_RPM
    clearance_mm: float | None = DEFAULT_CLEARANCE_MM
    coupler: str | None = DEFAULT_COUPLER
    _unknown_allowed: bool = field(default=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        allow = self._unknown_allowed
        if not (allow and self.coupler is None):
            check_coupler(self.coupler)
        if not (allow and self.speed_rpm is None):
            object.__setattr__(self, "speed_rpm", check_speed_rpm(self.speed_rpm))
        if not (allow and self.clearance_mm is None):
            object.__setattr__(self, "clearance_mm", check_clearance_mm(self.clearance_mm))

    @classmethod
    def checked(cls, *, where: str, **values: Any) -> "Conditions":
        """Build conditions; a ConfigError's message starts with ``where`` (a file, "options", a URL)."""
        try:
            return cls(**values)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    @classmethod
    def from_text(cls, *, where: "str | dict[str, str]", base: "Conditions | None" = None, **texts: Any) -> "Conditions":
        """Conditions from typed text (options, URL values): ``texts`` are field names with text (or None:
        take ``base``'s value, default the nominal conditions). Text that is not a number reaches the
        same check as any other bad value, so the message is the same wherever it was typed.

        ``where`` prefixes a message: one text for all, or one per field (e.g. ``{"speed_rpm": "--speed"}``).
        """
        unknown = set(texts) - set(CONDITION_FIELDS)
        if unknown:
            raise TypeError(f"not a condition: {sorted(unknown)}")
        values = (base or NOMINAL_CONDITIONS).as_dict()
        allow = base is not None and base._unknown_allowed
        for name in CONDITION_FIELDS:  # one field at a time: the message names where that value came from
            text = texts.get(name)
            if text is None:
                continue
            values[name] = text if name == "coupler" else number_from_text(text)
            origin = where.get(name, "options") if isinstance(where, dict) else where
            cls.checked(where=origin, _unknown_allowed=True, **{name: values[name]})
        return cls.checked(where=where if isinstance(where, str) else "options", _unknown_allowed=allow, **values)

    @classmethod
    def unknown(cls) -> "Conditions":
        """Conditions nobody stated (all three ``None``): what a recording from a real port gets without them."""
        return cls(None, None, None, _unknown_allowed=True)

    @classmethod
    def from_record(cls, record: Any, *, where: str) -> "Conditions":
        """The conditions stored in a session or other record (a mapping with :data:`CONDITION_FIELDS`;
        missing or ``None`` values are unknown); ConfigError prefixed with ``where`` for a bad value."""
        if not isinstance(record, dict):
            raise ConfigError(f"{where}: conditions must be a mapping of {', '.join(CONDITION_FIELDS)}, got {shown(record)}")
        values = {k: record.get(k) for k in CONDITION_FIELDS}
        return cls.checked(where=where, _unknown_allowed=True, **values)

    @property
    def known(self) -> bool:
        """All three conditions were stated."""
        return self.speed_rpm is not None and self.clearance_mm is not None and self.coupler is not None

    def with_(self, **changes: Any) -> "Conditions":
        """A copy with some values changed (validated again)."""
        return replace(self, **changes)

    @property
    def crank_rad_s(self) -> float:
        """Nominal crank speed (rad/s); NaN if unknown."""
        return float("nan") if self.speed_rpm is None else rpm_to_rad_s(self.speed_rpm)

    @property
    def radial_clearance_m(self) -> float:
        """Radial clearance of joint B (m); NaN if unknown."""
        return float("nan") if self.clearance_mm is None else radial_clearance_m(self.clearance_mm)

    def as_dict(self) -> dict[str, Any]:
        """``{"speed_rpm", "clearance_mm", "coupler"}`` (the session attribute layout; ``None`` = unknown)."""
        return {"speed_rpm": self.speed_rpm, "clearance_mm": self.clearance_mm, "coupler": self.coupler}

    def label(self) -> str:
        """Short text for file names and titles, e.g. ``415rpm_0.5mm_aluminium-4mm`` (``unknown`` parts)."""
        speed = "unknown" if self.speed_rpm is None else f"{self.speed_rpm:g}"
        clearance = "unknown" if self.clearance_mm is None else f"{self.clearance_mm:g}"
        return f"{speed}rpm_{clearance}mm_{self.coupler or 'unknown-coupler'}"


NOMINAL_CONDITIONS = Conditions()
