"""The firmware's target build (STM32F103C8 "Blue Pill") cross-compiles with Debian's toolchain.

Skips without ``arm-none-eabi-gcc`` on a developer's machine; in CI (``CI=true``) .ci/run installs
``gcc-arm-none-eabi`` and a missing toolchain fails.
"""
from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess

import pytest

from conftest import FIRMWARE_DIR


@pytest.fixture(scope="module")
def target_build(tmp_path_factory):
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("make") is None:
        message = "the firmware's target build needs arm-none-eabi-gcc and make (apt-get install gcc-arm-none-eabi make)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message + " — required in CI")
        pytest.skip(message)
    out = tmp_path_factory.mktemp("firmware-target")
    res = subprocess.run(["make", "-C", FIRMWARE_DIR, "target", f"BUILD={out}"], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    return out / "stm32f103", res.stdout


def test_target_fits_the_blue_pill_and_boots_into_the_reset_handler(target_build):
    build, stdout = target_build
    m = re.search(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+[0-9a-f]+\s+\S*labrig-fw.elf$", stdout, re.M)
    assert m, stdout  # make target prints arm-none-eabi-size's table
    text, data, bss = map(int, m.groups())
    assert text + data <= 64 * 1024 and data + bss + 1024 <= 20 * 1024
    image = (build / "labrig-fw.bin").read_bytes()
    assert len(image) == text + data
    sp, reset = struct.unpack_from("<II", image)
    assert sp == 0x2000_0000 + 20 * 1024  # top of RAM
    syms = subprocess.run(["arm-none-eabi-nm", str(build / "labrig-fw.elf")], capture_output=True, text=True).stdout
    addr = {name: int(a, 16) for a, _, name in (line.split() for line in syms.splitlines() if len(line.split()) == 3)}
    assert reset == addr["Reset_Handler"] | 1  # a Thumb address
    vectors = struct.unpack_from("<59I", image)
    assert vectors[16 + 11] == addr["DMA1_Channel1_IRQHandler"] | 1  # the sampling interrupt
    assert vectors[16 + 37] == addr["USART1_IRQHandler"] | 1
    assert b'"sample_period_ns":' in image and b"labrig-fw-1.0 (stm32f103c8 blue pill)" in image
