"""Bad input over the whole CLI (issue 9 item 10), run as a real subprocess with a timeout per case.

For every case: the exit code is the expected one (2: the input's fault, 1: a runtime fault), a failure is
exactly one ``labrig: error:`` line on stderr, never a traceback, never an "internal error", never a hang,
and no file that existed before is changed (nothing is overwritten without ``--force``).

The default run takes a representative subset (:data:`QUICK`); ``-m slow`` runs the whole table. The
table is also a script: ``python tests/test_cli_fuzz.py [python]`` runs every case with that interpreter
and prints the failures (how the before/after counts of the report were measured).
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

TIMEOUT_S = 90.0  # per case: a loaded 2-core machine starts Python + numpy + h5py in a few seconds
BIG = "9" * 5001
S = "{s}"  # the recorded session of the fixture
D = "{d}"  # the fixture's folder (existing.csv, existing.html, existing.png, a_file, ro/ if mountable)

#: (id, argv after `labrig`, expected exit code)
CASES: list[tuple[str, list[str], int]] = [
    # --- acquire: numbers
    ("duration-inf", ["acquire", "--duration", "inf"], 2),
    ("duration-1e308", ["acquire", "--duration", "1e308"], 2),
    ("duration-neg", ["acquire", "--duration", "-1"], 2),
    ("duration-nan", ["acquire", "--duration", "nan"], 2),
    ("duration-zero", ["acquire", "--duration", "0"], 2),
    ("samples-1e26", ["acquire", "--samples", "1e26"], 2),
    ("samples-huge-int", ["acquire", "--samples", "1" + "0" * 26], 2),
    ("samples-zero", ["acquire", "--samples", "0"], 2),
    ("samples-neg", ["acquire", "--samples", "-5"], 2),
    ("speed-zero", ["acquire", "--speed", "0"], 2),
    ("speed-neg", ["acquire", "--speed", "-1"], 2),
    ("speed-1e308", ["acquire", "--speed", "1e308"], 2),
    ("speed-nan", ["acquire", "--speed", "nan"], 2),
    ("speed-big-int", ["acquire", "--speed", BIG], 2),
    ("speed-text", ["acquire", "--speed", "fast"], 2),
    ("clearance-nan", ["acquire", "--clearance", "nan"], 2),
    ("coupler-unknown", ["acquire", "--coupler", "wood"], 2),
    ("both-duration-samples", ["acquire", "--duration", "1", "--samples", "10"], 2),
    ("port-and-simulate", ["acquire", "--port", "sim://rig", "--simulate"], 2),
    ("unknown-option", ["acquire", "--bogus"], 2),
    # --- acquire: sim:// and replay:// options
    ("sim-nan-clearance", ["acquire", "--port", "sim://rig?clearance=nan&speed=1e9", "--samples", "100"], 2),
    ("sim-speed-1e9", ["acquire", "--port", "sim://rig?speed=1e9", "--samples", "100"], 2),
    ("sim-stall-neg", ["acquire", "--port", "sim://rig?stall=-1&stall_after=0", "--samples", "100"], 2),
    ("sim-stall-inf", ["acquire", "--port", "sim://rig?stall=inf&stall_after=0", "--samples", "100"], 2),
    ("sim-corrupt-2", ["acquire", "--port", "sim://rig?corrupt=2", "--samples", "100"], 2),
    ("sim-frame-0", ["acquire", "--port", "sim://rig?frame=0", "--samples", "100"], 2),
    ("sim-seed-neg", ["acquire", "--port", "sim://rig?seed=-1", "--samples", "100"], 2),
    ("sim-unknown-key", ["acquire", "--port", "sim://rig?sped=3", "--samples", "100"], 2),
    ("sim-rate-bad", ["acquire", "--port", "sim://rig?rate=fast", "--samples", "100"], 2),
    ("sim-disconnect-nan", ["acquire", "--port", "sim://rig?disconnect_after=nan", "--samples", "100"], 2),
    ("replay-unknown-key", ["acquire", "--port", "replay://" + S + "?bogus=1", "--samples", "100"], 2),
    ("replay-speed-key", ["acquire", "--port", "replay://" + S + "?speed=3", "--samples", "100"], 2),
    ("replay-missing-file", ["acquire", "--port", "replay://" + D + "/missing.h5", "--samples", "100"], 2),
    ("replay-not-a-session", ["acquire", "--port", "replay://" + D + "/existing.csv", "--samples", "100"], 2),
    ("spy-existing-log", ["acquire", "--port", "spy://sim://rig?file=" + D + "/existing.csv", "--samples", "100"], 2),
    ("no-such-port", ["acquire", "--port", "/dev/ttyNOPE0", "--samples", "100"], 1),
    # --- acquire: outputs
    ("output-exists", ["acquire", "--simulate", "--fast", "--samples", "100", "-o", S], 2),
    ("output-under-file", ["acquire", "--simulate", "--fast", "--samples", "100", "-o", D + "/a_file/x.h5"], 2),
    ("output-is-folder", ["acquire", "--simulate", "--fast", "--samples", "100", "-o", D], 2),
    ("output-read-only", ["acquire", "--simulate", "--fast", "--samples", "100", "-o", D + "/ro/x.h5"], 2),
    ("config-missing", ["acquire", "--config", D + "/missing.toml"], 2),
    ("config-not-toml", ["acquire", "--config", D + "/existing.html"], 2),
    # --- simulate-device
    ("simdev-duration-neg", ["simulate-device", "--duration", "-1"], 2),
    ("simdev-duration-inf", ["simulate-device", "--duration", "inf"], 2),
    ("simdev-clearance-nan", ["simulate-device", "--clearance", "nan"], 2),
    ("simdev-speed-5000", ["simulate-device", "--speed", "5000"], 2),
    ("simdev-url-bad", ["simulate-device", "--url", "sim://rig?stall=-1"], 2),
    ("simdev-seed-neg", ["simulate-device", "--seed", "-1", "--duration", "1"], 2),
    # --- model
    ("kin-step-1e-7", ["model", "kinematics", "--step-deg", "1e-7"], 2),
    ("kin-step-zero", ["model", "kinematics", "--step-deg", "0"], 2),
    ("kin-step-nan", ["model", "kinematics", "--step-deg", "nan"], 2),
    ("kin-speed-zero", ["model", "kinematics", "--speed", "0"], 2),
    ("kin-speed-neg", ["model", "kinematics", "--speed", "-1"], 2),
    ("kin-speed-1e308", ["model", "kinematics", "--speed", "1e308"], 2),
    ("kin-L1-1e308", ["model", "kinematics", "--param", "L1=1e308"], 2),
    ("kin-L1-nan", ["model", "kinematics", "--param", "L1=nan"], 2),
    ("kin-param-unknown", ["model", "kinematics", "--param", "Q=1"], 2),
    ("kin-plot-exists", ["model", "kinematics", "--plot", D + "/existing.png"], 2),
    ("forces-speed-inf", ["model", "forces", "--speed", "inf"], 2),
    ("impacts-plot-bad-suffix", ["model", "impacts", "--plot", D + "/x.txt"], 2),
    ("spring-speed-nan", ["model", "spring-optimise", "--speed", "nan"], 2),
    ("modelsim-duration-nan", ["model", "simulate", "--duration", "nan"], 2),
    ("modelsim-duration-1e308", ["model", "simulate", "--duration", "1e308"], 2),
    ("modelsim-speed-text", ["model", "simulate", "--speed", "fast"], 2),
    ("modelsim-output-exists", ["model", "simulate", "--duration", "0.1", "-o", S], 2),
    # --- session tools
    ("info-missing", ["info", D + "/missing.h5"], 2),
    ("info-not-session", ["info", D + "/existing.csv"], 2),
    ("recover-no-journal", ["recover", S], 2),
    ("recover-missing", ["recover", D + "/missing.h5"], 2),
    ("export-exists", ["export", S, "--csv", D + "/existing.csv"], 2),
    ("export-read-only", ["export", S, "--csv", D + "/ro/x.csv"], 2),
    ("export-bad-channel", ["export", S, "--csv", D + "/new.csv", "--channel", "nope"], 2),
    ("export-bad-suffix", ["export", S, "--csv", D + "/new.txt"], 2),
    ("report-exists", ["report", S, "-o", D + "/existing.html"], 2),
    ("report-read-only", ["report", S, "-o", D + "/ro/r.html"], 2),
    ("report-under-file", ["report", S, "-o", D + "/a_file/r.html"], 2),
    ("overlay-plot-exists", ["analyze", "overlay", S, "--plot", D + "/existing.png"], 2),
    ("overlay-read-only", ["analyze", "overlay", S, "--plot", D + "/ro/o.png"], 2),
    ("impacts-plot-exists", ["analyze", "impacts", S, "--plot", D + "/existing.png"], 2),
    ("impacts-chunk-zero", ["analyze", "impacts", S, "--chunk-samples", "0"], 2),
    ("compare-csv-exists", ["analyze", "compare", S, "--csv", D + "/existing.csv"], 2),
    ("compare-csv-read-only", ["analyze", "compare", S, "--csv", D + "/ro/c.csv"], 2),
    ("replay-to-exists", ["replay", S, "--to", D + "/existing.png"], 2),
    ("replay-to-itself", ["replay", S, "--to", S, "--force"], 2),
    ("replay-to-read-only", ["replay", S, "--to", D + "/ro/r.h5"], 2),
    ("replay-rate-bad", ["replay", S, "--to", D + "/new.h5", "--rate", "fast"], 2),
    ("demo-duration-inf", ["demo", "--duration", "inf", "--output-dir", D + "/demo"], 2),
]

#: the default run: one case of each kind of fault
QUICK = {"duration-inf", "samples-1e26", "sim-nan-clearance", "replay-unknown-key", "spy-existing-log",
         "output-under-file", "output-read-only", "simdev-duration-neg", "kin-step-1e-7", "kin-L1-1e308",
         "recover-no-journal", "report-exists", "no-such-port"}


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and "ro" not in p.relative_to(folder).parts}


def make_fixture(folder: Path, python: str = sys.executable) -> dict[str, str]:
    """The fixture folder: a short recorded session, some existing files, a read-only mount if possible."""
    folder.mkdir(parents=True, exist_ok=True)
    session = folder / "s.h5"
    if not session.exists():
        subprocess.run([python, "-m", "labrig", "acquire", "--simulate", "--fast", "--samples", "9000", "-o",
                        str(session), "--no-progress"], check=True, capture_output=True, timeout=300)
    for name, text in (("existing.csv", "a,b\n1,2\n"), ("existing.html", "<p>keep me</p>\n"),
                       ("existing.png", "not really a png\n"), ("a_file", "a file, not a folder\n")):
        (folder / name).write_text(text)
    ro = folder / "ro"
    ro.mkdir(exist_ok=True)
    if not os.path.ismount(ro):  # a read-only filesystem (root ignores permission bits): a ro tmpfs if allowed
        subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)], capture_output=True)
    return {"s": str(session), "d": str(folder)}


def run_case(args: list[str], expected: int, places: dict[str, str], python: str = sys.executable) -> list[str]:
    """Run one case; returns what was wrong with it (empty: fine)."""
    folder = Path(places["d"])
    argv = [a.format(**places) for a in args]
    before = _digests(folder)
    try:
        r = subprocess.run([python, "-m", "labrig", *argv], capture_output=True, text=True, timeout=TIMEOUT_S,
                           stdin=subprocess.DEVNULL, env={**os.environ, "LABRIG_DEBUG": "0"})
    except subprocess.TimeoutExpired:
        return [f"hang (no exit within {TIMEOUT_S:g} s)"]
    problems = []
    errors = [line for line in r.stderr.splitlines() if line.startswith("labrig: error:")]
    if r.returncode != expected:
        problems.append(f"exit {r.returncode}, expected {expected}: {r.stderr.strip()[-300:]}")
    if expected and len(errors) != 1:
        problems.append(f"{len(errors)} error lines: {r.stderr.strip()[-300:]}")
    if "Traceback" in r.stderr or "internal error" in r.stderr:
        problems.append(f"traceback or internal error: {r.stderr.strip()[-300:]}")
    if any(len(line) > 600 for line in errors):
        problems.append("an error line longer than 600 characters")
    after = _digests(folder)
    changed = [name for name, digest in before.items() if after.get(name) != digest]
    if changed:
        problems.append(f"existing file(s) changed: {changed}")
    return problems


@pytest.fixture(scope="module")
def places(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    places = make_fixture(folder)
    yield places
    if os.path.ismount(folder / "ro"):
        subprocess.run(["umount", str(folder / "ro")], capture_output=True)


def _run_table(cases, places) -> dict[str, list[str]]:
    readonly = os.path.ismount(Path(places["d"]) / "ro")
    todo = [(cid, args, code) for cid, args, code in cases if readonly or "read-only" not in cid]
    with ThreadPoolExecutor(max_workers=2) as pool:  # two cases at a time: the machine has two cores
        results = pool.map(lambda case: (case[0], run_case(case[1], case[2], places)), todo)
        return {cid: problems for cid, problems in results if problems}


def test_quick_subset_of_bad_input(places):
    failures = _run_table([c for c in CASES if c[0] in QUICK], places)
    assert not failures, failures


@pytest.mark.slow
def test_the_whole_table_of_bad_input(places):
    failures = _run_table(CASES, places)
    assert not failures, failures


def test_force_overwrites_and_only_then(places, tmp_path):
    """--force is what lets an output be replaced; without it the file is kept byte for byte."""
    target = tmp_path / "out.csv"
    target.write_text("keep\n")
    assert run_case(["export", "{s}", "--csv", str(target)], 2, places) == []
    assert target.read_text() == "keep\n"
    r = subprocess.run([sys.executable, "-m", "labrig", "export", places["s"], "--csv", str(target), "--force"],
                       capture_output=True, text=True, timeout=TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    assert target.read_text().startswith("t_s [s],")


if __name__ == "__main__":  # python tests/test_cli_fuzz.py [PYTHON]: the whole table, failures listed
    import tempfile

    python = sys.argv[1] if len(sys.argv) > 1 else sys.executable
    with tempfile.TemporaryDirectory(prefix="labrig-fuzz-") as tmp:
        where = make_fixture(Path(tmp), python)
        bad = {}
        with ThreadPoolExecutor(max_workers=2) as pool:
            for cid, problems in pool.map(lambda c: (c[0], run_case(c[1], c[2], where, python)), CASES):
                if problems:
                    bad[cid] = problems
                    print(f"FAIL {cid}: {problems[0][:200]}")
        if os.path.ismount(Path(tmp) / "ro"):
            subprocess.run(["umount", str(Path(tmp) / "ro")], capture_output=True)
        print(f"{len(CASES) - len(bad)} of {len(CASES)} cases pass, {len(bad)} fail")
