"""What the browser tests share: Debian's chromium, a dashboard served on 127.0.0.1 for one test
(and stopped with every process it started), and a route that refuses any request leaving the machine."""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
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


def served_url(log: Path) -> str:
    """The URL `fruitapp app` printed, with its launch token."""
    found = re.search(r"fruitapp dashboard: (http://\S+)", log.read_text())
    assert found, log.read_text()
    return found.group(1)


@contextlib.contextmanager
def serve_dashboard(data: Path, tmp_path: Path):
    """`fruitapp app --data-root data` on a free port: yields (url with token, runs folder, server pid)."""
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


def offline_route(outside: list[str]):
    """A Playwright route handler: the page must work without the internet; others are recorded and refused."""
    def route(route):
        target = route.request.url
        if target.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:", "about:")):
            route.continue_()
        else:
            outside.append(target)
            route.abort()
    return route


def open_dashboard(playwright, url: str, outside: list[str]):
    """Chromium on the served page, 1366x1200, refusing every request off the machine: (browser, context, page)."""
    browser = playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
    context = browser.new_context(viewport={"width": 1366, "height": 1200})
    context.route("**/*", offline_route(outside))
    page = context.new_page()
    page.goto(url, timeout=90_000)
    return browser, context, page


def shoot_map(context, map_url: str, path: Path) -> float:
    """The 3D map full-page in a new tab, saved to ``path`` once drawn; the picture's grey-level spread
    (a blank page has none). The tab is closed."""
    import cv2
    import numpy as np

    viewer = context.new_page()
    try:
        viewer.set_viewport_size({"width": 1000, "height": 700})
        viewer.goto(map_url, timeout=60_000)
        viewer.locator("canvas").first.wait_for(timeout=60_000)
        viewer.wait_for_timeout(4000)
        viewer.screenshot(path=str(path))
    finally:
        viewer.close()
    image = cv2.imread(str(path))
    return 0.0 if image is None else float(np.std(image))


def type_caliper_mean(page, mm: str, trees: int) -> None:
    """Type a caliper mean on the Yield tab (shown) and wait for the yield of ``trees`` trees."""
    box = page.locator(".widget-inline-hbox:has-text('Caliper mean') input").first
    box.fill(mm)
    box.press("Enter")
    page.wait_for_function(f"() => {{ const e = document.querySelector('.fruitapp-yield');"
                           f" return e && / kg on {trees} trees/.test(e.innerText); }}", timeout=30_000)


def count_fruit(page, timeout: int = 240_000) -> None:
    """Press Count fruit and wait for this count's own "Counted.". A "Counted." left on the page by an
    earlier count is marked first: it is shown until the click reaches the kernel, and a test that took
    it for this count would check the tabs while the count still runs, then see its end switch to the
    Counts tab."""
    page.evaluate("() => document.querySelectorAll('b').forEach(b => { if (b.innerText.trim() === 'Counted.')"
                  " b.dataset.earlier = '1'; })")
    page.get_by_role("button", name="Count fruit").click()
    page.locator("b:not([data-earlier])").filter(has_text=re.compile(r"^Counted\.$")).first.wait_for(timeout=timeout)


PAGE_LIMIT_MS = 600_000
"""How long a browser test waits for the page to reach a state before it gives up: a guard against a
hung page, not a pace. On a loaded machine a kernel took over 90 s to draw the page; the waits end as
soon as the page shows the state (or an error, which fails the test at once with its words)."""


def wait_for_page_state(page, text: str, limit_ms: int = PAGE_LIMIT_MS, exact: bool = False) -> None:
    """Wait until the page shows ``text``; an error the page shows in red first fails the test with it."""
    found = page.wait_for_function(
        "([text, exact]) => { const b = document.body ? document.body.innerText : '';"
        " const bad = [...document.querySelectorAll('.fruitapp p.bad')].map(e => e.innerText).join(' ');"
        " if (exact ? b.split('\\n').some(l => l.trim() === text) : b.includes(text)) return 'ok';"
        " return bad ? 'error: ' + bad : null; }", arg=[text, exact], timeout=limit_ms)
    said = found.json_value()
    if said != "ok":
        raise AssertionError(f"waiting for {text!r}, the page said {said}")
