"""The served dashboard in a real browser: Voila on 127.0.0.1, Debian's chromium driven by Playwright.

The test counts a small rendered orchard from the page, moves the size slider and sees the corrected
count change, downloads the report, and checks that the 3D map draws. Screenshots go to
$FRUITAPP_TEST_ARTIFACTS (or the test's tmp folder).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(os.environ["FRUITAPP_TEST_ARTIFACTS"]) if os.environ.get("FRUITAPP_TEST_ARTIFACTS") else None
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, proc: subprocess.Popen, timeout: float = 90) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the dashboard server exited with code {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"the dashboard did not listen on 127.0.0.1:{port} within {timeout}s")


@pytest.fixture
def served_dashboard(tmp_path, rendered_orchard):
    data = tmp_path / "data"
    shutil.copytree(rendered_orchard, data / "small orchard")
    port = free_port()
    log = open(tmp_path / "voila.log", "w")
    env = dict(os.environ, FRUITAPP_RUNS_DIR=str(tmp_path / "runs"), FRUITAPP_KERNEL_IDLE_S="4")
    proc = subprocess.Popen([sys.executable, "-m", "fruitapp.cli", "app", "--port", str(port),
                             "--data-root", str(data)], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True, env=env)
    try:
        wait_for_port(port, proc)
        yield served_url(tmp_path / "voila.log"), tmp_path / "runs", proc.pid
    finally:
        os.killpg(proc.pid, 15)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()
        log.close()


def served_url(log: Path) -> str:
    """The URL `fruitapp app` printed, with its launch token."""
    found = re.search(r"fruitapp dashboard: (http://\S+)", log.read_text())
    assert found, log.read_text()
    return found.group(1)


PLOTTED_POINTS = ("() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(p => (p.data || [])"
                  ".reduce((n, t) => n + ((t.x || t.values || t.z || []).length), 0))")
"""Points in each drawn plotly chart: an empty chart has axes but no points."""


def _kernels(pid: int) -> int:
    import psutil

    return sum("ipykernel" in " ".join(c.cmdline()) for c in psutil.Process(pid).children(recursive=True))


def _corrected_total(page) -> str:
    text = page.locator("table.fruitapp-summary").inner_text()
    return re.search(r"Count / ground truth\s+\S+ / \S+\s+(\d+) /", text).group(1)


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (make test installs it)")
def test_count_tune_export_and_map_in_the_browser(served_dashboard, tmp_path):
    from playwright.sync_api import sync_playwright

    url, runs, server = served_dashboard
    shots = ARTIFACTS or tmp_path
    shots.mkdir(parents=True, exist_ok=True)
    outside: list[str] = []

    def offline(route):  # the page must work without the internet: record and refuse anything else
        target = route.request.url
        if target.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:", "about:")):
            route.continue_()
        else:
            outside.append(target)
            route.abort()

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            context = browser.new_context(viewport={"width": 1366, "height": 768}, accept_downloads=True)
            context.route("**/*", offline)
            page = context.new_page()
            page.goto(url, timeout=90_000)
            page.get_by_text("fruitapp: fruit counts per tree").wait_for(timeout=90_000)
            page.get_by_text("Not counted yet").wait_for(timeout=30_000)
            page.get_by_role("button", name="Count fruit").click()
            page.locator("table.fruitapp-summary").wait_for(timeout=240_000)
            page.get_by_text("Counted.", exact=True).wait_for(timeout=30_000)  # not "...once the fruit are counted."
            page.locator(".js-plotly-plot").first.wait_for(timeout=30_000)
            page.wait_for_function(f"() => ({PLOTTED_POINTS})().some(n => n > 0)", timeout=30_000)
            page.screenshot(path=str(shots / "dashboard_counted.png"))
            before = _corrected_total(page)
            # drag the size range's lower handle to the right: fruit below it are now "too small"
            handle = page.locator(".noUi-target:has(.noUi-handle-upper) .noUi-handle-lower").first  # the size range
            box = handle.bounding_box()
            page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            page.mouse.down()
            page.mouse.move(box["x"] + 70, box["y"] + box["height"] / 2, steps=8)
            page.mouse.up()
            page.wait_for_timeout(1500)
            page.screenshot(path=str(shots / "dashboard_after_drag.png"))
            page.wait_for_function(
                "(before) => { const t = document.querySelector('table.fruitapp-summary');"
                " const m = t && t.innerText.match(/Count \\/ ground truth\\s+\\S+ \\/ \\S+\\s+(\\d+) \\//);"
                " return m && m[1] !== before; }", arg=before, timeout=30_000)
            assert int(_corrected_total(page)) < int(before)
            page.get_by_role("button", name="Export report").click()
            link = page.get_by_role("link", name="report.html")
            link.wait_for(timeout=60_000)
            with page.expect_download() as download:
                link.click()
            report = tmp_path / "report.html"
            download.value.save_as(report)
            text = report.read_text()
            assert "Fruit count report" in text and "Thresholds used" in text and "plotly" in text
            assert (next(runs.iterdir()) / "report.html").exists() and (next(runs.iterdir()) / "counts.csv").exists()
            page.get_by_role("tab", name="3D map").click()
            map_link = page.get_by_role("link", name="Open the map full-page")
            map_link.wait_for(timeout=60_000)
            page.screenshot(path=str(shots / "dashboard_map_tab.png"))
            map_url = map_link.get_attribute("href")
            assert map_url.startswith("http://127.0.0.1:")
            viewer = context.new_page()
            viewer.set_viewport_size({"width": 1000, "height": 700})
            viewer.goto(map_url, timeout=60_000)
            viewer.locator("canvas").first.wait_for(timeout=60_000)
            viewer.wait_for_timeout(4000)
            viewer.screenshot(path=str(shots / "map.png"))
            import cv2

            image = cv2.imread(str(shots / "map.png"))
            assert image is not None and float(np.std(image)) > 5, "the 3D map drew a blank page"
            assert "Traceback" not in page.content()
            viewer.close()
            for _ in range(3):  # a user reloading: the run reopens with its charts drawn
                page.reload(timeout=90_000)
                page.get_by_text("Opened the saved counts").wait_for(timeout=90_000)
            page.wait_for_function(f"() => ({PLOTTED_POINTS})().some(n => n > 0)", timeout=30_000)
            page.screenshot(path=str(shots / "dashboard_reloaded.png"))
            assert "Websocket" not in page.inner_text("body")  # no viser banner above the page
            deadline = time.time() + 40  # the pages left behind lose their kernels
            while _kernels(server) > 1 and time.time() < deadline:
                time.sleep(1)
            assert _kernels(server) <= 1
            assert not outside, f"requests left this machine: {sorted(set(outside))[:5]}"
        finally:
            browser.close()
