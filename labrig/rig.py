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
from dataclasses import dataclass, replace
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


def check_speed_rpm(speed_rpm: Any) -> float:
    """The crank speed as a float, or ConfigError (exit 2) naming the rule."""
    if not _is_number(speed_rpm) or not math.isfinite(speed_rpm) or not 0 < speed_rpm <= MAX_SPEED_RPM:
        raise ConfigError(f"speed must be a crank speed in rpm between 0 and {MAX_SPEED_RPM:g}, got {speed_rpm!r}")
    return float(speed_rpm)


def check_clearance_mm(clearance_mm: Any) -> float:
    """The diametral clearance as a float, or ConfigError (exit 2) naming the rule."""
    if not _is_number(clearance_mm) or not math.isfinite(clearance_mm) or not 0 <= clearance_mm <= MAX_CLEARANCE_MM:
        raise ConfigError(f"clearance must be 0..{MAX_CLEARANCE_MM:g} mm (sleeve minus journal diameter), "
                          f"got {clearance_mm!r}")
    return float(clearance_mm)


def check_coupler(coupler: Any) -> str:
    """The coupler name, or ConfigError (exit 2) listing the couplers."""
    if not isinstance(coupler, str) or coupler not in COUPLER_NAMES:
        raise ConfigError(f"unknown coupler {coupler!r}; choose one of {', '.join(COUPLER_NAMES)}")
    return coupler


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
    """

    speed_rpm: float = DEFAULT_SPEED_RPM
    clearance_mm: float = DEFAULT_CLEARANCE_MM
    coupler: str = DEFAULT_COUPLER

    def __post_init__(self) -> None:
        check_coupler(self.coupler)
        object.__setattr__(self, "speed_rpm", check_speed_rpm(self.speed_rpm))
        object.__setattr__(self, "clearance_mm", check_clearance_mm(self.clearance_mm))

    @classmethod
    def checked(cls, *, where: str, **values: Any) -> "Conditions":
        """Build conditions; a ConfigError's message starts with ``where`` (a file, "options", a URL)."""
        try:
            return cls(**values)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def with_(self, **changes: Any) -> "Conditions":
        """A copy with some values changed (validated again)."""
        return replace(self, **changes)

    @property
    def crank_rad_s(self) -> float:
        """Nominal crank speed (rad/s)."""
        return rpm_to_rad_s(self.speed_rpm)

    @property
    def radial_clearance_m(self) -> float:
        """Radial clearance of joint B (m)."""
        return radial_clearance_m(self.clearance_mm)

    def as_dict(self) -> dict[str, Any]:
        """``{"speed_rpm", "clearance_mm", "coupler"}`` (the session attribute layout)."""
        return {"speed_rpm": self.speed_rpm, "clearance_mm": self.clearance_mm, "coupler": self.coupler}


NOMINAL_CONDITIONS = Conditions()
