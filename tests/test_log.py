"""--verbose / --quiet, anywhere on the line of any command, set what labrig tells on stderr (real CLI)."""
from __future__ import annotations

import subprocess
import sys


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "labrig", *args], capture_output=True, text=True, timeout=120)


def test_verbose_tells_which_device_answered_and_quiet_hides_it(tmp_path):
    loud = _run("acquire", "--simulate", "--fast", "--duration", "0.2", "-o", str(tmp_path / "a.h5"), "--verbose")
    assert loud.returncode == 0, loud.stderr
    assert "sample period 244000 ns" in loud.stderr and "DEBUG" in loud.stderr
    quiet = _run("-q", "acquire", "--simulate", "--fast", "--duration", "0.2", "-o", str(tmp_path / "b.h5"), "--progress")
    assert quiet.returncode == 0, quiet.stderr
    assert "sample period" not in quiet.stderr and "crank" not in quiet.stderr  # no log line, no progress line
    normal = _run("acquire", "--simulate", "--fast", "--duration", "0.2", "-o", str(tmp_path / "c.h5"))
    assert normal.returncode == 0 and "sample period" not in normal.stderr  # details only with --verbose


def test_the_flags_are_not_taken_for_arguments_after_a_double_dash(tmp_path):
    r = _run("info", "--", "-q")
    assert r.returncode == 2 and "-q" in r.stderr
