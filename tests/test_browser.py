"""The served dashboard in a real browser: Voila on 127.0.0.1, Debian's chromium driven by Playwright."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import write_dataset

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(os.environ.get("FRUITAPP_TEST_ARTIFACTS", "")) if os.environ.get("FRUITAPP_TEST_ARTIFACTS") else None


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
def served_dashboard(tmp_path):
    data = write_dataset(tmp_path / "data" / "demo orchard", trees={"tree A": 3, "tree B": 2}, truth={"tree A": 4})
    port = free_port()
    log = open(tmp_path / "voila.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "fruitapp.cli", "app", "--port", str(port),
                             "--data-root", str(data.parent)], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        wait_for_port(port, proc)
        yield f"http://127.0.0.1:{port}/"
    finally:
        os.killpg(proc.pid, 15)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
            proc.wait()
        log.close()


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (make test installs it)")
def test_dashboard_page_shows_the_dataset(served_dashboard, tmp_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 900})
            page.goto(served_dashboard, timeout=90_000)
            page.get_by_text("fruitapp: fruit counts per tree").wait_for(timeout=90_000)
            table = page.locator("table.fruitapp-trees")
            table.wait_for(timeout=30_000)
            assert "tree A" in table.inner_text() and "tree B" in table.inner_text()
            page.wait_for_function("() => [...document.images].some(i => i.naturalWidth > 0)", timeout=30_000)
            # picking another tree goes through the kernel; the page must survive it without an error
            page.locator("select").nth(1).select_option("tree B")
            page.wait_for_timeout(500)
            shot = (ARTIFACTS or tmp_path) / "dashboard.png"
            shot.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(shot), full_page=True)
            assert "Traceback" not in page.content()
        finally:
            browser.close()
