"""The live view in a real headless browser (Debian's chromium, DevTools protocol over a pipe: tests/_cdp.py).

The page loads, its traces advance, an impact injected into the simulated rig's acceleration is
detected and drawn where it happened, and the browser reports no console error. The screenshot is kept
at ``tests/artefacts/live_view.png`` (gitignored; CI keeps it as a test artefact).

Skips only when chromium is missing outside CI (``CI=true`` makes a missing browser a failure).
"""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest

from _cdp import Browser, find_chromium
from labrig.live import LiveServer, LiveSource
from live_feed import FS, RealTimeFeeder, simulated_rig

ARTEFACT = Path(__file__).resolve().parent / "artefacts" / "live_view.png"
CHROMIUM = find_chromium()

if CHROMIUM is None and os.environ.get("CI") != "true":
    pytest.skip("chromium is not installed (apt-get install chromium); CI installs it", allow_module_level=True)


def _wait(browser, expression, timeout=30.0):
    deadline = time.monotonic() + timeout
    value = None
    while time.monotonic() < deadline:
        value = browser.evaluate(expression)
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"page never satisfied {expression!r} (last {value!r})")


def test_live_view_in_headless_chromium(tmp_path):
    assert CHROMIUM is not None, "CI=true but no chromium: .ci/run must install it (apt-get install chromium)"
    signals, specs = simulated_rig(speed_rpm=277.0, clearance_mm=1.0)
    source = LiveSource(window_s=4.0, title="simulated rig, 277 rpm, 1.0 mm, steel-5mm")
    source.begin(specs)
    source.warn("HealthWarning: example warning shown by the test (a sensor health message goes here)")
    impact_s = 2.5
    gap = (int(1.2 * FS), int(1.28 * FS))  # samples lost on the link
    feeder = RealTimeFeeder(source, signals, specs, impact_sample=int(impact_s * FS), amplitude_m_s2=-1500.0, gap=gap)
    source.start()
    browser = None
    with LiveServer(source, 0) as server:
        feeder.start()
        try:
            browser = Browser(CHROMIUM, tmp_path / "chromium-profile", width=1280, height=900)
            browser.send("Page.navigate", url=server.url)
            _wait(browser, "window.labrigLive && window.labrigLive.draws > 0")
            title = browser.evaluate("document.title")
            assert title == "labrig live view"
            panels = browser.evaluate("Array.from(document.querySelectorAll('#panels canvas')).map(c => c.dataset.channel)")
            assert panels == ["accel", "tach", "current", "strain_bridge"]
            # the traces advance: the session time at the right edge grows, and the pixels change
            t1 = browser.evaluate("window.labrigLive.tEnd")
            px1 = browser.evaluate("document.querySelector('#panels canvas').toDataURL()")
            time.sleep(1.0)
            t2 = browser.evaluate("window.labrigLive.tEnd")
            px2 = browser.evaluate("document.querySelector('#panels canvas').toDataURL()")
            assert t2 > t1 + 0.5 and px1 != px2
            # the injected impact is drawn at its time with its peak, once detected (after the noise window)
            _wait(browser, f"window.labrigLive.data.impacts.some(i => Math.abs(i[0] - {impact_s}) < 0.003)", 30)
            peak = browser.evaluate(f"window.labrigLive.data.impacts.find(i => Math.abs(i[0] - {impact_s}) < 0.003)[1]")
            assert abs(peak) > 1200
            assert browser.evaluate("window.labrigLive.impactsDrawn") >= 1
            # the page's own envelope holds the burst's extreme in the bucket where it was injected
            low = browser.evaluate(
                "(function(){const s=window.labrigLive, b=Math.floor(%f/s.meta.bucket_s); let m=Infinity;"
                "for (let id=b-1; id<=b+1; id++){ m=Math.min(m, s.ringLow(0, id)); } return m;})()" % impact_s)
            assert low < -1200
            assert browser.evaluate("document.getElementById('nrev').textContent") not in ("", "0")
            rpm = float(browser.evaluate("document.getElementById('rpm').textContent"))
            assert 260 < rpm < 295
            assert "example warning" in browser.evaluate("document.getElementById('warnings').textContent")
            assert browser.evaluate("document.getElementById('ngap').textContent") == "1"
            assert browser.evaluate("document.getElementById('lost').textContent") == str(gap[1] - gap[0])
            rate = float(_wait(browser, "document.getElementById('rate').textContent.replace('–', '')"))
            assert 0.8 * FS < rate < 1.2 * FS
            # a few seconds more, so the impact sits inside the window with some trace after it
            time.sleep(0.5)
            shot = browser.screenshot(tmp_path / "live_view.png")
            ARTEFACT.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shot, ARTEFACT)
            assert shot.stat().st_size > 20_000
            assert browser.console_errors() == []
            assert browser.evaluate("window.labrigLive.errors") == 0
        finally:
            feeder.stop()
            if browser is not None:
                browser.close()
            source.stop()
