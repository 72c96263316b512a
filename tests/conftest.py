"""Shared fixtures."""
from __future__ import annotations

import os
import shutil
import subprocess

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture
def tiny_fs(tmp_path, request):
    """A real, tiny tmpfs (4 MiB unless the test says otherwise via indirect parametrisation)."""
    size = getattr(request, "param", "4m")
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a tmpfs")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount tmpfs here: {res.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)




def dead_accelerometer_device(url: str):
    """A simulated DAQ (``url``) whose accelerometer input is open: it reads 0 V, to the count."""
    from labrig.drivers.daq import DaqDevice, open_port
    from labrig.drivers.simulator import RigSignals, SimConfig, SimulatedDaq

    class Unplugged(RigSignals):
        def counts(self, first, n):
            out = super().counts(first, n)
            out[:, 0] = 32768
            return out

    port = open_port(url)
    cfg = SimConfig.from_url(url)
    port.device = SimulatedDaq(cfg, source=Unplugged(cfg))
    return DaqDevice(port, url=url)
