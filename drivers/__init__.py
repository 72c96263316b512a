"""Sensor drivers, wire protocol, transports and simulated devices (installed as ``labrig.drivers``).

Importing this package registers the ``sim://`` URL scheme with pyserial
(``serial.protocol_handler_packages``), so a simulated rig opens like any other port.
"""
from __future__ import annotations

import serial

if "labrig.drivers" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("labrig.drivers")
