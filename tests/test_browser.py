"""The served dashboard in a real browser: Voila on 127.0.0.1, Debian's chromium driven by Playwright.

The test does what a user does and checks what they would see: counts a small rendered orchard from
the page (the bars say what the table says), looks at every tab (the histogram has bars, the tree
view's legend has the table's numbers), moves the size slider with the 3D map open (the map's iframe
stays, its colours follow), downloads the report, switches to another dataset (the old numbers go at
once), and reloads (the charts come back, one kernel stays). Screenshots of every tab go
to $FRUITAPP_TEST_ARTIFACTS (or the test's tmp folder).
"""

from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from browserkit import (
    ARGS,
    CHROMIUM,
    offline_route,
    serve_dashboard,
    shoot_map,
    type_caliper_mean,
    wait_for_page_state,
)

pytestmark = pytest.mark.browser

ARTIFACTS = Path(os.environ["FRUITAPP_TEST_ARTIFACTS"]) if os.environ.get("FRUITAPP_TEST_ARTIFACTS") else None


@pytest.fixture
def served_dashboard(tmp_path, rendered_orchard):
    data = tmp_path / "data"
    shutil.copytree(rendered_orchard, data / "small orchard")
    # a second dataset to switch to (not counted): one tree of the first
    shutil.copytree(rendered_orchard / "tree_01", data / "tiny orchard" / "tree_01")
    with serve_dashboard(data, tmp_path) as served:
        yield served


PLOTTED_POINTS = ("() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(p => (p.data || [])"
                  ".reduce((n, t) => n + ((t.x || t.values || t.z || []).length), 0))")
"""Points in each drawn plotly chart: an empty chart has axes but no points."""


def _kernels(pid: int) -> int:
    """Live kernels under the server (one that exits while counted, a zombie, is not live)."""
    import psutil

    def is_kernel(process) -> bool:
        try:
            return "ipykernel" in " ".join(process.cmdline())
        except psutil.Error:
            return False

    return sum(is_kernel(c) for c in psutil.Process(pid).children(recursive=True))


BARS = ("() => { const p = Array.from(document.querySelectorAll('.js-plotly-plot'))"
        ".find(p => p.layout && p.layout.title && p.layout.title.text === 'Fruit per tree');"
        " return p ? Object.fromEntries(p.data.map(t => [t.name, Array.from(t.y || [])])) : null; }")
"""The counts chart's bars as drawn: {trace name: [y per tree]}."""
TABLE = ("() => { const t = document.querySelector('table.fruitapp-counts'); if (!t) return null;"
         " return Array.from(t.querySelectorAll('tbody tr:not(.fruitapp-note)')).map(r => Array.from(r.cells).map(c => c.innerText)); }")
"""The per-tree table's body rows as shown."""
BUNDLES = ("() => performance.getEntriesByType('resource')"
           ".filter(e => e.name.includes('/voila/static/plotly-widget-')).length")
"""How many times the page fetched plotly's chart script (plotlywidget.py): once, whatever the charts."""
TABS = ("Counts", "Fruit size", "Tree view", "3D map", "Yield", "Dataset", "Label")


def _bars_match_the_table(page) -> None:
    bars, rows = page.evaluate(BARS), page.evaluate(TABLE)
    assert bars and rows, (bars, rows)
    assert bars["before correction"] == [int(r[1]) for r in rows], (bars, rows)
    assert bars["corrected count"] == [int(r[2]) for r in rows], (bars, rows)


def _every_tab(page, shots: Path, when: str) -> None:
    page.set_viewport_size({"width": 1366, "height": 1500})  # the whole tab in one picture
    for name in TABS:
        page.get_by_role("tab", name=name).click()
        page.wait_for_timeout(1500 if name in ("Tree view", "3D map", "Yield", "Label") else 500)  # drawn when picked
        page.screenshot(path=str(shots / f"{when}_{name.lower().replace(' ', '_')}.png"))
    page.get_by_role("tab", name="Counts").click()
    page.set_viewport_size({"width": 1366, "height": 768})


CUT_WORDS = """() => Array.from(document.querySelectorAll('.fruitapp button, .lm-TabBar-tabLabel'))
  .filter(e => e.offsetParent && (e.innerText || '').trim() && e.scrollWidth > e.clientWidth + 1)
  .map(e => e.innerText.trim())"""
TABLE_SCROLLS = """() => { const t = document.querySelector('table.fruitapp-counts');
  if (!t || !t.offsetParent) return null; const box = t.closest('.widget-html-content') || t.parentElement;
  return t.getBoundingClientRect().right > box.getBoundingClientRect().right + 1; }"""


def _nothing_cut(page, shots: Path) -> None:
    """At 1024 and 1366 px no button or tab shows cut words ("Count fr...", "Apply fitted rul...");
    at 1366 the per-tree table fits without scrolling sideways."""
    for width in (1024, 1366):
        page.set_viewport_size({"width": width, "height": 900})
        for name in ("Counts", "Label"):
            page.get_by_role("tab", name=name).click()
            page.wait_for_timeout(1200)
            assert page.evaluate(CUT_WORDS) == [], (width, name, page.evaluate(CUT_WORDS))
            page.screenshot(path=str(shots / f"width_{width}_{name.lower()}.png"))
        page.get_by_role("tab", name="Counts").click()
        page.wait_for_timeout(500)
        if width == 1366:
            assert page.evaluate(TABLE_SCROLLS) is False, "the per-tree table runs past its tab at 1366 px"
    # 1024 x 768: the tabs start in the screen's upper 40% (the header took 420 px), every Label button lies
    # inside the page
    page.set_viewport_size({"width": 1024, "height": 768})
    page.get_by_role("tab", name="Label").click()
    page.wait_for_timeout(1200)
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(shots / "screen_1024x768_label.png"))
    assert page.get_by_role("tab", name="Counts").bounding_box()["y"] < 0.4 * 768
    for name in ("Use and count", "Fine-tune"):
        box = page.get_by_role("button", name=name).bounding_box()
        assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= 1024, (name, box)
    page.get_by_role("tab", name="Counts").click()
    page.wait_for_timeout(800)
    page.screenshot(path=str(shots / "screen_1024x768_counts.png"), full_page=True)
    # the charts fit the page: none runs past the window's right edge
    overflow = page.evaluate("() => Array.from(document.querySelectorAll('.js-plotly-plot')).filter(p => p.offsetParent)"
                             ".map(p => p.getBoundingClientRect().right - document.documentElement.clientWidth)")
    assert overflow and max(overflow) <= 1, overflow
    page.set_viewport_size({"width": 1366, "height": 768})


def _drag_size_floor(page, pixels: int) -> None:
    """Drag the size range's lower handle right: fruit below it are now "too small"."""
    handle = page.locator(".noUi-target:has(.noUi-handle-upper) .noUi-handle-lower").first
    box = handle.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + pixels, box["y"] + box["height"] / 2, steps=8)
    page.mouse.up()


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

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            context = browser.new_context(viewport={"width": 1366, "height": 768}, accept_downloads=True)
            context.route("**/*", offline_route(outside))
            page = context.new_page()
            page.goto(url, timeout=90_000)
            wait_for_page_state(page, "fruitapp: fruit counts per tree")
            page.get_by_text("Not counted yet").wait_for(timeout=30_000)
            page.get_by_role("button", name="Count fruit").click()
            page.locator("table.fruitapp-summary").wait_for(timeout=240_000)
            page.get_by_text("Counted.", exact=True).wait_for(timeout=30_000)  # not "...once the fruit are counted."
            page.locator(".js-plotly-plot").first.wait_for(timeout=30_000)
            page.wait_for_function(f"() => ({PLOTTED_POINTS})().some(n => n > 0)", timeout=30_000)
            page.screenshot(path=str(shots / "dashboard_counted.png"))
            _bars_match_the_table(page)                # not the bars of an earlier run
            _every_tab(page, shots, "counted")
            _nothing_cut(page, shots)
            assert page.evaluate(BUNDLES) == 1, "plotly's chart script was not loaded once for all the charts"
            before = _corrected_total(page)
            # the histogram has bars; the tree view's legend has the table's numbers
            page.get_by_role("tab", name="Fruit size").click()
            page.wait_for_function(f"() => ({PLOTTED_POINTS})().some(n => n > 0)", timeout=30_000)
            sizes = page.evaluate("() => Array.from(document.querySelectorAll('.js-plotly-plot'))"
                                  ".filter(p => p.offsetParent).map(p => (p.data || []).filter(t => t.type === 'histogram')"
                                  ".reduce((n, t) => n + (t.x || []).length, 0))")
            assert sum(sizes) > 0, sizes
            rows = page.evaluate(TABLE)
            page.get_by_role("tab", name="Tree view").click()
            legend = page.get_by_text(re.compile(r"^counted \(\d+\)$"))
            legend.wait_for(timeout=30_000)
            assert legend.inner_text() == f"counted ({rows[0][2]})", (legend.inner_text(), rows[0])
            assert page.locator("img.fruitapp-crop").count() == int(rows[0][1])
            # a crop's click opens the fruit's best view: a frame it was seen in, the fruit marked
            crop = page.locator("img.fruitapp-crop").last
            first, last = (int(n) for n in re.search(r"frames (\d+)-(\d+)", crop.get_attribute("title")).groups())
            frame_src = "() => Array.from(document.querySelectorAll('.widget-image')).find(i => i.offsetParent).src"
            before_click = page.evaluate(frame_src)
            crop.click()
            page.wait_for_function(f"(before) => ({frame_src})() !== before", arg=before_click, timeout=30_000)
            readout = page.evaluate("() => Array.from(document.querySelectorAll('.widget-slider')).find(s => s.offsetParent"
                                    " && s.querySelector('label').innerText.trim() === 'Frame')"
                                    ".querySelector('.widget-readout').innerText")
            assert first <= int(readout) <= last, (readout, first, last)
            # the 3D map open while a slider moves: the same iframe, new colours
            page.get_by_role("tab", name="3D map").click()
            map_link = page.get_by_role("link", name="Open the map full-page")
            map_link.wait_for(timeout=60_000)
            map_url = map_link.get_attribute("href")
            frame = page.locator("iframe").first
            frame.wait_for(timeout=30_000)
            page.wait_for_timeout(5000)                # the map's first draw
            page.evaluate("() => { window.__fruitMap = document.querySelector('iframe'); }")
            legend_before = page.locator(".fruitapp-map-legend").inner_text()
            map_before = frame.screenshot()
            _drag_size_floor(page, 70)
            page.wait_for_function(
                "(before) => { const e = document.querySelector('.fruitapp-map-legend');"
                " return e && e.innerText !== before; }", arg=legend_before, timeout=30_000)
            page.wait_for_timeout(2500)
            assert page.evaluate("() => document.querySelector('iframe') === window.__fruitMap"), "the map reloaded"
            import cv2

            changed = [cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR) for b in (map_before, frame.screenshot())]
            assert float(np.abs(changed[0].astype(int) - changed[1].astype(int)).mean()) > 0.05, "the map's colours stayed"
            page.screenshot(path=str(shots / "dashboard_map_after_slider.png"))
            page.get_by_role("tab", name="Counts").click()
            page.wait_for_function(
                "(before) => { const t = document.querySelector('table.fruitapp-summary');"
                " const m = t && t.innerText.match(/Count \\/ ground truth\\s+\\S+ \\/ \\S+\\s+(\\d+) \\//);"
                " return m && m[1] !== before; }", arg=before, timeout=30_000)
            assert int(_corrected_total(page)) < int(before)
            page.wait_for_timeout(1000)
            _bars_match_the_table(page)
            # sizes and yield: the user types a caliper mean on the Yield tab
            page.get_by_role("tab", name="Yield").click()
            page.get_by_text("The 3D model has no unit yet").wait_for(timeout=30_000)
            type_caliper_mean(page, "80", trees=2)
            page.wait_for_function("() => Array.from(document.querySelectorAll('.js-plotly-plot')).some(p =>"
                                   " p.offsetParent && p.layout && p.layout.title && p.layout.title.text === "
                                   "'Yield per tree (kg)' && (p.data || []).some(t => (t.y || []).length === 2))",
                                   timeout=30_000)
            page.wait_for_timeout(1000)
            page.screenshot(path=str(shots / "dashboard_yield.png"), full_page=True)
            page.get_by_role("tab", name="Counts").click()
            page.wait_for_function("() => document.querySelector('table.fruitapp-counts').innerText.includes('yield (kg)')",
                                   timeout=30_000)
            page.screenshot(path=str(shots / "dashboard_sized_table.png"), full_page=True)
            assert page.evaluate(TABLE_SCROLLS) is False, "with the size columns the table runs past its tab at 1366 px"
            page.get_by_role("button", name="Export report").click()
            link = page.get_by_role("link", name=re.compile(r"_report\.html$"))
            link.wait_for(timeout=60_000)
            with page.expect_download() as download:
                link.click()
            assert re.fullmatch(r"small_orchard_\d{4}-\d\d-\d\d_report\.html", download.value.suggested_filename)
            report = tmp_path / "report.html"
            download.value.save_as(report)
            text = report.read_text()
            assert "Fruit count: small orchard" in text and "Counting rules used" in text and "plotly" in text
            assert "all 2 trees" in text and text.count("data:image/jpeg") == 2 and "Size and yield" in text
            run = next(p for p in runs.iterdir() if p.is_dir())  # beside it: last_dataset.json, the page's memory
            assert (run / "report.html").exists() and (run / "counts.csv").exists()
            # the map comes through the page's own server (one port, the page's token): it works wherever
            # the page does (an SSH tunnel, an office server)
            own = re.match(r"(http://[^/]+)/", page.url).group(1)
            assert re.fullmatch(r"/fruitapp-map/\d+/", map_url), map_url
            assert shoot_map(context, own + map_url, shots / "map.png") > 5, "the 3D map drew a blank page"
            stranger = browser.new_context()  # no token, no cookie: sent to the token's login page, no map
            try:
                refused = stranger.request.get(own + map_url)
                assert "/login" in refused.url and "viser" not in refused.text().lower(), refused.url
            finally:
                stranger.close()
            other_port = int(map_url.split("/")[2]) + 1
            assert context.request.get(f"{own}/fruitapp-map/{other_port}/").status == 404  # only the maps' ports
            assert "Traceback" not in page.content()
            # a click on a heading sorts by it, a second click turns the order
            sort_picker = page.locator(".widget-dropdown").filter(has=page.locator("label", has_text="Sort trees by"))
            picked = "(label) => { const d = Array.from(document.querySelectorAll('.widget-dropdown')).find(d =>" \
                     " d.innerText.includes('Sort trees by')); const s = d.querySelector('select');" \
                     " return s.options[s.selectedIndex].text.replace(/\\u00a0/g, ' ') === label; }"
            page.locator("table.fruitapp-counts th", has_text=re.compile("^corrected")).click()
            page.wait_for_function(picked, arg="corrected", timeout=30_000)
            page.get_by_role("button", name="smallest first").wait_for(timeout=30_000)
            page.wait_for_function("() => document.querySelector('table.fruitapp-counts th[title*=\"orted by this column\"]')"
                                   ".innerText.startsWith('corrected')", timeout=30_000)
            ascending = [int(r[2]) for r in page.evaluate(TABLE)]
            assert ascending == sorted(ascending), ascending
            page.locator("table.fruitapp-counts th", has_text=re.compile("^corrected")).click()
            page.get_by_role("button", name="largest first").wait_for(timeout=30_000)
            page.wait_for_function("() => document.querySelector('table.fruitapp-counts th[title*=\"orted by this column\"]')"
                                   ".innerText.includes('\u25bc')", timeout=30_000)
            descending = [int(r[2]) for r in page.evaluate(TABLE)]
            assert descending == sorted(descending, reverse=True), descending
            assert sort_picker.count() == 1
            # another dataset: the old numbers leave the page at once (test_browser_walk switches and
            # reloads at random and checks every tab after each step)
            page.locator("select").first.select_option(label="tiny orchard")
            page.get_by_text("Not counted yet").wait_for(timeout=30_000)
            assert page.locator("table.fruitapp-summary").count() == 0 and page.locator("table.fruitapp-counts").count() == 0
            assert page.evaluate(f"() => ({PLOTTED_POINTS})().every(n => n === 0)")
            page.screenshot(path=str(shots / "dashboard_switched.png"))
            page.locator("select").first.select_option(label="small orchard")
            page.get_by_text("Opened the saved counts").wait_for(timeout=60_000)
            page.reload(timeout=90_000)  # a user reloading: the run reopens with its charts drawn
            wait_for_page_state(page, "Opened the saved counts")
            page.wait_for_function(f"() => ({PLOTTED_POINTS})().some(n => n > 0)", timeout=30_000)
            page.wait_for_timeout(1000)
            _bars_match_the_table(page)
            page.screenshot(path=str(shots / "dashboard_reloaded.png"))
            assert "Websocket" not in page.inner_text("body")  # no viser banner above the page
            deadline = time.time() + 40  # the page left behind loses its kernel
            while _kernels(server) > 1 and time.time() < deadline:
                time.sleep(1)
            assert _kernels(server) <= 1
            assert not outside, f"requests left this machine: {sorted(set(outside))[:5]}"
        finally:
            browser.close()
