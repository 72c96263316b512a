"""Run every ``benchmarks/bench_*.py`` as a subprocess in turn and print its output.

Run: ``.venv/bin/python benchmarks/run_all.py [--only NAME[,NAME]] [--skip NAME[,NAME]] [-- ARGS...]``

Each benchmark runs with the same interpreter, one after the other (they time things: never in
parallel), from the repository root; its output is streamed as it comes. ``NAME`` is the part after
``bench_`` (e.g. ``acquisition``). Arguments after ``--`` are passed to every benchmark (only
useful with ``--only``). The exit code is 1 if any benchmark failed. No assertions on the figures.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _names(text: str | None) -> set[str]:
    return {n.strip().removeprefix("bench_").removesuffix(".py") for n in (text or "").split(",") if n.strip()}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        extra = argv[argv.index("--") + 1:]
        argv = argv[:argv.index("--")]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma list of benchmark names to run (default: all)")
    ap.add_argument("--skip", help="comma list of benchmark names to leave out")
    args = ap.parse_args(argv)
    only, skip = _names(args.only), _names(args.skip)
    scripts = sorted(HERE.glob("bench_*.py"))
    chosen = [s for s in scripts if (not only or s.stem.removeprefix("bench_") in only)
              and s.stem.removeprefix("bench_") not in skip]
    unknown = only - {s.stem.removeprefix("bench_") for s in scripts}
    if unknown:
        print(f"run_all: no benchmark named {', '.join(sorted(unknown))}; have "
              f"{', '.join(s.stem.removeprefix('bench_') for s in scripts)}", file=sys.stderr)
        return 2
    failed: list[str] = []
    summary: list[tuple[str, int, float]] = []
    for script in chosen:
        print(f"\n######## {script.name} ########", flush=True)
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, str(script), *extra], cwd=HERE.parent)
        elapsed = time.monotonic() - t0
        summary.append((script.name, proc.returncode, elapsed))
        if proc.returncode != 0:
            failed.append(script.name)
    print("\n######## summary ########")
    for name, rc, elapsed in summary:
        print(f"{name:28s} {'ok' if rc == 0 else f'FAILED (exit {rc})':>16s} {elapsed:8.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
