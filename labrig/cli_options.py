"""Options shared by the ``labrig`` commands, validated by the one rule set of :mod:`labrig.rig`.

The conditions (``--speed``, ``--clearance``, ``--coupler``) are read as text and handed to
:class:`labrig.rig.Conditions`: a bad value ("fast", nan, 5000, a 5001-digit number) gets the same
one-line message as the same value in a ``rig.toml``, a ``sim://`` URL or ``labrig simulate-device``.
"""
from __future__ import annotations

from typing import Any, Optional

import typer

from labrig.rig import COUPLER_NAMES, Conditions

#: where each condition's option is named in messages
CONDITION_FLAGS: dict[str, str] = {"speed_rpm": "--speed", "clearance_mm": "--clearance", "coupler": "--coupler"}


def conditions_from_options(base: Conditions | None = None, **texts: Optional[str]) -> Conditions:
    """The :class:`Conditions` of the options given (None: ``base``'s, default the nominal ones)."""
    return Conditions.from_text(where=CONDITION_FLAGS, base=base, **texts)


def speed_option(default: Any = None) -> Any:
    """``--speed RPM``, as text (validated by :class:`Conditions`)."""
    shown = "" if default is None else f" [{default:g}]"
    return typer.Option(default if default is None else f"{default:g}", "--speed", metavar="RPM",
                        help=f"Crank speed, rpm (0 < speed <= 2000){shown}.", show_default=False)


def clearance_option(default: Any = None) -> Any:
    """``--clearance MM``, as text (validated by :class:`Conditions`)."""
    shown = "" if default is None else f" [{default:g}]"
    return typer.Option(default if default is None else f"{default:g}", "--clearance", metavar="MM",
                        help=f"Joint B clearance, mm (sleeve minus journal diameter, 0..2; 0 = ideal joint){shown}.",
                        show_default=False)


def coupler_option(default: Any = None) -> Any:
    """``--coupler NAME`` (validated by :class:`Conditions`)."""
    shown = "" if default is None else f" [{default}]"
    return typer.Option(default, "--coupler", metavar="NAME", help=f"Coupler bar: {' | '.join(COUPLER_NAMES)}{shown}.",
                        show_default=False)
