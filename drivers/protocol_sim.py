"""pyserial URL handler for ``sim://`` — a simulated rig DAQ as just another serial port.

Registered through ``serial.protocol_handler_packages`` when :mod:`labrig.drivers` is imported, so
``serial.serial_for_url("sim://rig?speed=277&clearance=1.0&coupler=steel-5mm&seed=1")`` returns an
object with the ordinary pyserial API whose other end is :class:`~labrig.drivers.simulator.SimulatedDaq`.
"""
from __future__ import annotations

import threading
import time

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from labrig.drivers.simulator import SimConfig, SimulatedDaq
from labrig.errors import DisconnectedError


class Serial(SerialBase):
    """In-process serial port whose peer is a simulated device.

    At ``rate=real`` the device is polled: every ``in_waiting`` / ``read`` lets it send what its
    clock says is due. At ``rate=max`` it runs in a thread of its own, as hardware runs beside the
    host, staying up to :attr:`AHEAD_BYTES` ahead of the reader (the kernel's serial buffer), so
    generating the signals does not take turns with decoding them.
    """

    #: rate=max: bytes the device thread keeps ready before it waits for the reader (0: always polled)
    AHEAD_BYTES = 4 << 20

    def __init__(self, *args, **kwargs) -> None:
        self.device: SimulatedDaq | None = None
        self._rx: list[bytes] = []  # what the device sent, as it sent it (appending copies nothing)
        self._rx_bytes = 0
        self._rx_ready = threading.Condition()  # guards _rx, _rx_bytes and _lost
        self._device_lock = threading.Lock()  # commands and production take turns at the device
        self._lost: DisconnectedError | None = None
        self._commands_waiting = 0  # host writes waiting for the device (the device thread lets them in first)
        self._producer: threading.Thread | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self.device = self._make_device(self.port)  # a LabrigError (a bad option: UsageError) goes to the caller
        self.is_open = True
        if getattr(self.device.config, "rate", "real") == "max" and self.AHEAD_BYTES > 0:
            self._producer = threading.Thread(target=self._produce_ahead, name="labrig-sim-device", daemon=True)
            self._producer.start()

    def _make_device(self, url: str):
        """The device at the other end of the link (subclasses: other sources, e.g. replay://)."""
        return SimulatedDaq(SimConfig.from_url(url))

    def close(self) -> None:
        self.is_open = False
        with self._rx_ready:
            self._rx_ready.notify_all()
        if self._producer is not None:
            self._producer.join()
            self._producer = None
        super().close()

    def _reconfigure_port(self) -> None:  # nothing to configure on a simulated link
        pass

    # --- the device's side ----------------------------------------------------------------
    def _produce_once(self, device) -> bool:
        """Let the device send what it has; False once it has disconnected."""
        lost = None
        with self._device_lock:
            try:
                chunk = device.produce()
            except DisconnectedError as exc:
                chunk, lost = b"", exc
        with self._rx_ready:
            if chunk:
                self._rx.append(chunk)
                self._rx_bytes += len(chunk)
            if lost is not None:
                self._lost = lost
            if chunk or lost is not None:
                self._rx_ready.notify_all()
        return bool(chunk) or lost is None

    def _produce_ahead(self) -> None:
        while self.is_open:
            with self._rx_ready:
                while self.is_open and (self._rx_bytes >= self.AHEAD_BYTES or self._commands_waiting):
                    self._rx_ready.wait(0.05)
            device = self.device  # looked up each time: the device may be swapped after open (tests)
            if not self.is_open or self._lost is not None or device is None:
                return
            with self._device_lock:
                idle = not getattr(device, "running", True)
            if not self._produce_once(device):
                return
            if idle:
                time.sleep(0.001)  # not streaming: only command replies to pass on

    # --- the host's side ------------------------------------------------------------------
    def _pump(self) -> None:
        """Polled mode: let the device send what is due. Raises once it is gone and nothing is left."""
        if self._producer is None and self._lost is None:
            self._produce_once(self.device)
        if self._lost is not None and not self._rx:
            raise SerialException(f"simulated device disconnected: {self._lost}") from self._lost

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        self._pump()
        return self._rx_bytes

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while True:
            self._pump()
            if self._rx_bytes >= size or (self._rx and self._timeout == 0):
                break
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                break
            with self._rx_ready:
                if self._rx_bytes < size and self._lost is None:
                    self._rx_ready.wait(0.002 if remaining is None else min(remaining, 0.002))
        with self._rx_ready:
            data = b"".join(self._rx)  # one piece: no copy
            self._rx.clear()
            if size < len(data):
                data, rest = data[:size], data[size:]
                self._rx.append(rest)
            self._rx_bytes -= len(data)
            self._rx_ready.notify_all()
        return data

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        # a command goes in before the next batch of frames, as on hardware (a lock alone is not fair:
        # the device thread could take it again and again and fill its whole buffer first)
        with self._rx_ready:
            self._commands_waiting += 1
        try:
            with self._device_lock:
                self.device.receive(bytes(data))
        finally:
            with self._rx_ready:
                self._commands_waiting -= 1
                self._rx_ready.notify_all()
        return len(data)

    def reset_input_buffer(self) -> None:
        with self._rx_ready:
            self._rx.clear()
            self._rx_bytes = 0
            self._rx_ready.notify_all()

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
