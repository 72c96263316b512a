"""Signals and physics (installed as ``labrig.analysis``); never touches a serial port.

- :mod:`labrig.analysis.model` — the mechanism model (pure physics);
- :mod:`labrig.analysis.signals` — signal analysis (pure functions on arrays);
- the session-aware layer above both: ``pipeline`` (analyse a session), ``overlay`` (measured vs model),
  ``campaign`` (several sessions), ``report`` (HTML), ``plots`` (figures).
"""
