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


# --- firmware (tests/test_firmware*.py) ---------------------------------------------------------

FIRMWARE_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "firmware")


def pytest_addoption(parser):
    parser.addoption("--port", action="store", default=None, metavar="PORT",
                     help="serial port of a real labrig DAQ board (e.g. /dev/ttyACM0, /dev/ttyUSB0): runs the "
                          "opt-in hardware tests of tests/test_firmware_device.py (skipped without it)")


@pytest.fixture(scope="session")
def firmware_host(tmp_path_factory):
    """The firmware's host build (``make -C firmware host``) in a temporary directory.

    Returns a dict with the paths of ``labrig-fw-host`` (the DAQ on a pty) and ``lr-codec``.
    Without gcc or make the tests skip on a developer's machine but fail in CI (``CI=true``), where
    the firmware must be built and checked.
    """
    missing = [tool for tool in ("gcc", "make") if shutil.which(tool) is None]
    if missing:
        message = f"firmware tests need {' and '.join(missing)} (apt-get install gcc make)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message + " — required in CI")
        pytest.skip(message)
    out = tmp_path_factory.mktemp("firmware-build")
    res = subprocess.run(["make", "-C", FIRMWARE_DIR, "host", f"BUILD={out}", "CC=gcc"],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"the firmware's host build failed:\n{res.stdout}\n{res.stderr}")
    return {"host": str(out / "labrig-fw-host"), "codec": str(out / "lr-codec")}
