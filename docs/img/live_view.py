"""Retake ``docs/img/live_view.png``: the live view of a real ``labrig acquire --simulate --live`` in headless chromium.

Run from the repository root (chromium installed): ``python docs/img/live_view.py [--seconds 14]``. The
acquisition is the simulated rig at 277 rpm, 1.0 mm, steel-5mm, recorded at real time by the CLI; the page is
the one a researcher opens, driven over the DevTools pipe of ``tests/_cdp.py``. The screenshot is taken once
the 10 s window is full; it fails if the page logged a console error or drew no impact.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
from _cdp import Browser, find_chromium  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=14.0, help="when to take the screenshot (s of recording)")
    ap.add_argument("--output", type=Path, default=ROOT / "docs" / "img" / "live_view.png")
    args = ap.parse_args(argv)
    chromium = find_chromium()
    if chromium is None:
        raise SystemExit("chromium is not installed (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen([sys.executable, "-m", "labrig", "acquire", "--simulate", "--speed", "277",
                                 "--clearance", "1.0", "--coupler", "steel-5mm", "--duration", str(args.seconds + 4),
                                 "-o", "sim-277rpm-1mm-steel-5mm.h5", "--live", "--no-progress"],
                                cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        url = None
        for line in proc.stderr:
            if line.startswith("live view: "):
                url = line.split("live view: ", 1)[1].strip()
                break
        if url is None:
            proc.wait()
            raise SystemExit("labrig acquire --live printed no URL")
        browser = Browser(chromium, Path(tmp) / "profile", width=1280, height=900)
        try:
            browser.send("Page.navigate", url=url)
            t_end = 0.0
            deadline = time.monotonic() + args.seconds + 30
            while t_end < args.seconds and time.monotonic() < deadline:
                time.sleep(0.25)
                t_end = browser.evaluate("window.labrigLive ? window.labrigLive.tEnd : 0") or 0.0
            shot = browser.screenshot(args.output)
            impacts = browser.evaluate("window.labrigLive.impactsDrawn")
            errors = browser.console_errors() + (["page errors"] if browser.evaluate("window.labrigLive.errors") else [])
            revs = browser.evaluate("document.getElementById('nrev').textContent")
        finally:
            browser.close()
            proc.wait(timeout=60)
    print(f"{shot}: at {t_end:.1f} s of recording, {impacts} impacts drawn, revolutions {revs}, console errors {errors}")
    return 1 if errors or not impacts else 0


if __name__ == "__main__":
    sys.exit(main())
