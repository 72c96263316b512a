"""pyserial URL handler for ``sim://`` — a simulated rig DAQ as just another serial port.

Registered through ``serial.protocol_handler_packages`` when :mod:`labrig.drivers` is imported, so
``serial.serial_for_url("sim://rig?speed=277&clearance=1.0&coupler=steel-5mm&seed=1")`` returns an
object with the ordinary pyserial API whose other end is :class:`~labrig.drivers.simulator.SimulatedDaq`.
"""
from __future__ import annotations

import time

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from labrig.drivers.simulator import SimConfig, SimulatedDaq
from labrig.errors import DisconnectedError, LabrigError


class Serial(SerialBase):
    """In-process serial port whose peer is a simulated device."""

    def __init__(self, *args, **kwargs) -> None:
        self.device: SimulatedDaq | None = None
        self._rx = bytearray()
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        try:
            self.device = self._make_device(self.port)
        except LabrigError as exc:
            raise SerialException(str(exc)) from exc
        self.is_open = True

    def _make_device(self, url: str):
        """The device at the other end of the link (subclasses: other sources, e.g. replay://)."""
        return SimulatedDaq(SimConfig.from_url(url))

    def close(self) -> None:
        self.is_open = False
        super().close()

    def _reconfigure_port(self) -> None:  # nothing to configure on a simulated link
        pass

    def _pump(self) -> None:
        try:
            self._rx += self.device.produce()
        except DisconnectedError as exc:
            if not self._rx:
                raise SerialException(f"simulated device disconnected: {exc}") from exc

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self._pump()
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while True:
            self._pump()
            if len(self._rx) >= size or (self._rx and self._timeout == 0):
                break
            if deadline is not None and time.monotonic() >= deadline:
                break
            time.sleep(0.002)
        data = bytes(self._rx[:size])
        del self._rx[:size]
        return data

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self.device.receive(bytes(data))
        return len(data)

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    def reset_output_buffer(self) -> None:
        pass

    @property
    def out_waiting(self) -> int:
        return 0

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass
