"""Options shared by the ``labrig`` commands, validated by the one rule set of :mod:`labrig.rig`.

The conditions (``--speed``, ``--clearance``, ``--coupler``) are read as text and handed to
:class:`labrig.rig.Conditions`: a bad value ("fast", nan, 5000, a 5001-digit number) gets the same
one-line message as the same value in a ``rig.toml``, a ``sim://`` URL or ``labrig simulate-device``.

Output files are checked by :func:`new_output` before any work: an existing file is overwritten only
with ``--force``; a folder that cannot be written is refused at once (exit 2).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Optional

import typer

from labrig.errors import UsageError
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


# ----------------------------------------------------------------------------- output files
def force_option() -> Any:
    """``--force``: overwrite an existing output file."""
    return typer.Option(False, "--force", help="Overwrite the output file(s) if they exist.")


def new_output(path: Path, *, force: bool = False, option: str = "--output", session: bool = False,
               replaced: bool = False) -> Path:
    """Check that ``path`` can be written as a new output file, before any work is done.

    Refuses (UsageError, exit 2, one line) an existing file without ``force``, a folder, a path under an
    existing file, and a folder that cannot be written (read-only filesystem, no permission). With
    ``force`` an existing file is removed first — unless ``replaced``: the caller writes a temporary file and
    renames it onto ``path``, so the old file stays until the new one is complete; a session file beside a
    journal or lock (a recording still running, or one to recover) is never removed.

    Returns the path.
    """
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{option} {path} is a folder; give a file name")
    if path.exists() or path.is_symlink():
        if session and any(Path(f"{path}{suffix}").exists() for suffix in (".journal", ".lock")):
            raise UsageError(f"{option} {path} is a session with a journal or lock beside it (being recorded, or "
                             "to recover with `labrig recover`); choose a new file name")
        if not force:
            raise UsageError(f"{option} {path} already exists; choose a new file name or pass --force to overwrite it")
    parent = path.parent
    while not parent.exists():  # the first folder that exists must be a folder we may write in
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: {parent} is a file, not a folder; choose another place")
    if not os.access(parent, os.W_OK | os.X_OK) or _read_only(parent):
        raise UsageError(f"{option} {path}: cannot write in {parent} (read-only or no permission); choose another place")
    if force and path.exists() and not replaced:
        path.unlink()
    return path


def _read_only(folder: Path) -> bool:
    """The folder is on a read-only filesystem (root ignores permission bits, not ST_RDONLY)."""
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


#: figure formats the plotting commands write (by extension)
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def check_plot(path: Optional[Path], force: bool = False, *, write: bool = True) -> None:
    """A ``--plot`` name with a figure suffix that may be written (:func:`new_output`); None passes."""
    if path is None:
        return
    if path.suffix.lower() not in PLOT_SUFFIXES:
        raise UsageError(f"cannot write a plot as '{path.suffix or path.name}'; use .png, .svg or .pdf")
    if write:
        new_output(path, force=force, option="--plot")
