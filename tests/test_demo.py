"""The README's main job: `labrig demo` records, analyses, plots and reports; README and CI agree."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_demo_runs_end_to_end(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "labrig", "demo", "--fast", "--output-dir", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "4098 samples" in text
    assert re.search(r"score against truth: precision [01]\.\d+, recall [01]\.\d+", text), text
    assert "impact rule" in text and "strain" in text
    for name in ("demo-session.h5", "demo-session-overlay.png", "demo-session-report.html"):
        path = out / name
        assert path.exists() and path.stat().st_size > 10_000, name
    html = (out / "demo-session-report.html").read_text()
    assert "<img" in html or "<svg" in html  # figures embedded: one self-contained file
    again = subprocess.run([sys.executable, "-m", "labrig", "demo", "--fast", "--duration", "0.6", "--output-dir",
                            str(out)], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr  # its own folder: a rerun replaces the last demo


def test_demo_never_replaces_files_it_did_not_make(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "demo-session.h5").write_bytes(b"a recording of my own")
    proc = subprocess.run([sys.executable, "-m", "labrig", "demo", "--fast", "--output-dir", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "not a demo folder" in proc.stderr and "--force" in proc.stderr
    assert (out / "demo-session.h5").read_bytes() == b"a recording of my own"
    assert sorted(p.name for p in out.iterdir()) == ["demo-session.h5"]


def test_ci_runs_exactly_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    commands = [c.strip() for c in re.findall(r"```\n(.+?)\n\s*```", readme)]
    test_cmd = next(c for c in commands if "pytest" in c)
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_cmd.strip() in [line.strip() for line in ci.splitlines()], (test_cmd, ci)
