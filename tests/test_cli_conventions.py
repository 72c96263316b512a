"""CLI conventions (issue 14): bare `labrig` prints its help, metavars are readable, completion is on."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest


def _labrig(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "labrig", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args", [(), ("model",), ("analyze",)])
def test_a_bare_group_prints_its_help_not_a_crushed_error(args):
    r = _labrig(*args)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"Usage: labrig {' '.join(args)}".rstrip()) and len(r.stdout.splitlines()) > 8
    assert "error" not in r.stderr


def test_no_command_shows_a_python_type_as_metavar():
    top = _labrig("--help").stdout
    commands = re.findall(r"^  ([a-z][a-z-]+)\s{2,}", top.split("Commands:")[1], re.M)
    assert "acquire" in commands and "model" in commands
    for command in commands:
        text = _labrig(command, "--help").stdout
        assert not re.search(r"<(list|float|int|str|path)\b", text), (command, text)


def test_shell_completion_is_on():
    assert "--show-completion" in _labrig("--help").stdout
