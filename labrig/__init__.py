"""labrig: acquisition, analysis and mechanism model for a four-bar test rig with joint clearance."""
from __future__ import annotations

__version__ = "0.1.0"

from labrig.errors import LabrigError  # noqa: E402

__all__ = ["__version__", "LabrigError"]
