"""Sensor drivers, wire protocol, transports and simulated devices (installed as ``labrig.drivers``).

Importing this package registers the ``sim://`` and ``replay://`` URL schemes with pyserial
(``serial.protocol_handler_packages``), so a simulated rig opens like any other port.
"""
from __future__ import annotations

import serial

for _package in ("labrig.drivers", "labrig"):  # sim:// here, replay:// (labrig.protocol_replay) in labrig
    if _package not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(_package)
