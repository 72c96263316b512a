"""pyserial URL handler for ``replay://`` — a recorded session played back as a serial port.

``serial.serial_for_url("replay:///abs/path/session.h5?rate=max&loop=0")`` (once
:mod:`labrig.replay` is imported, which registers the package ``labrig`` in
``serial.protocol_handler_packages``) returns an object with the ordinary pyserial API whose other
end is a :class:`labrig.replay.ReplayDaq`: the simulated device of ``sim://`` fed from the session.
Options: ``rate=real|max``, ``loop=0|1`` and the simulator's device options (``frame``, ``corrupt``,
``drop``, ``stall_after``, ``stall``, ``disconnect_after``, ``seed``, ``stream``).

Everything but making the device and closing is :class:`labrig.drivers.protocol_sim.Serial`.
"""
from __future__ import annotations

from labrig.drivers import protocol_sim
from labrig.replay import ReplayDaq, open_replay_device


class Serial(protocol_sim.Serial):
    """In-process serial port whose peer replays a recorded session."""

    device: ReplayDaq | None
    #: polled even at rate=max: reading the session holds the GIL, so a device thread would only take
    #: turns with the reader (measured: 0.30 s polled vs 0.37-0.61 s threaded for 600 s of data)
    AHEAD_BYTES = 0

    def _make_device(self, url: str) -> ReplayDaq:
        return open_replay_device(url)

    def close(self) -> None:
        device, self.device = self.device, None
        super().close()
        if device is not None:
            device.close()  # the session file
