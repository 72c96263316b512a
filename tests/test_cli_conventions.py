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


def _all_commands(group, path=("labrig",)):
    """Every (path, command) under ``group``, sub-groups included (through click's list/get_command: some
    commands are loaded only when named)."""
    import typer

    ctx = typer.Context(group)
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        yield (*path, name), command
        if hasattr(command, "commands"):
            yield from _all_commands(command, (*path, name))


def test_no_command_shows_a_python_type_as_metavar(capsys):
    """Every command's ``--help``, sub-commands included, through the entry point's own ``main`` in-process
    (a subprocess per command took 14 s; the subprocess path is covered by the bare-group test above)."""
    import typer

    from labrig.cli import app

    root = typer.main.get_command(app)
    seen = []
    for path, _ in _all_commands(root):
        with pytest.raises(SystemExit) as stop:
            root.main([*path[1:], "--help"])
        text = capsys.readouterr().out
        assert stop.value.code in (0, None) and text.startswith("Usage: labrig"), (path, text)
        assert not re.search(r"<(list|float|int|str|path)\b", text), (path, text)
        seen.append(path[-1])
    assert {"acquire", "model", "analyze", "report"} <= set(seen)
    assert len(seen) > 12, seen


def test_shell_completion_is_on():
    assert "--show-completion" in _labrig("--help").stdout
