"""The live view: a local web page showing a recording while it runs.

``labrig acquire --live``, ``labrig replay FILE --to OUT --live`` and ``labrig view FILE`` serve a page
on ``http://127.0.0.1:PORT/`` (loopback only) with the last seconds of every channel in physical units
(a min/max envelope, so no impact vanishes), the crank speed, the impacts as they are detected,
impacts per revolution, gaps and warnings. Stdlib HTTP server, hand-written JavaScript shipped in
the package: it works offline.

Modules: :mod:`~labrig.live.envelope` (bounded min/max decimator), :mod:`~labrig.live.source`
(the state, fed by the recorder or by :mod:`~labrig.live.tail`, the SWMR tailer),
:mod:`~labrig.live.impacts` (the one call into the impact detector), :mod:`~labrig.live.server`
(HTTP), :mod:`~labrig.live.run` (what the CLI calls).
"""
from labrig.live.envelope import Envelope, EnvelopeRing
from labrig.live.run import live_view, record_live, view_session
from labrig.live.server import LiveServer
from labrig.live.source import LiveSource

__all__ = ["Envelope", "EnvelopeRing", "LiveServer", "LiveSource", "live_view", "record_live", "view_session"]
