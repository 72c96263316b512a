"""Logging for labrig: every module logs to ``logging.getLogger(__name__)``; the CLI sets the level once.

Levels: ``--quiet`` shows warnings and errors only, the default adds what a researcher wants to see
(INFO: device identified, session closed), ``--verbose`` adds the details (DEBUG: frames, fsyncs, timings).
Library users configure logging as they like; labrig never calls :func:`logging.basicConfig` on import.
"""
from __future__ import annotations

import logging
import sys

#: verbosity: -1 quiet, 0 normal, 1 verbose (set by :func:`configure`; the CLI's progress lines read it)
verbosity = 0


def configure(level: int) -> None:
    """Send labrig's log records to stderr, one line each: ``level`` -1 (quiet), 0 (normal) or 1 (verbose)."""
    global verbosity
    verbosity = level
    logger = logging.getLogger("labrig")
    logger.setLevel({-1: logging.WARNING, 0: logging.INFO}.get(level, logging.DEBUG))
    if not any(getattr(h, "_labrig", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("labrig: %(message)s" if level < 1 else
                                               "labrig %(relativeCreated)8.0f ms %(name)s %(levelname)s: %(message)s"))
        handler._labrig = True  # type: ignore[attr-defined]
        logger.addHandler(handler)
        logger.propagate = False
