"""A whole row in a real browser: the row opens like a dataset (its trees listed from trees.csv, its
saved counts one line per tree), a tree of the row in the tree view with its neighbours' fruit, and
the whole row in the 3D map with its tree sections. Screenshots go to
$FRUITAPP_TEST_ARTIFACTS (or the test's tmp folder)."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest
from browserkit import CHROMIUM, open_dashboard, serve_dashboard, shoot_map, wait_for_page_state

pytestmark = pytest.mark.browser

ARTIFACTS = Path(os.environ["FRUITAPP_TEST_ARTIFACTS"]) if os.environ.get("FRUITAPP_TEST_ARTIFACTS") else None
TABLE = ("() => { const t = document.querySelector('table.fruitapp-counts'); if (!t) return null;"
         " return Array.from(t.querySelectorAll('tbody tr:not(.fruitapp-note)')).map(r => Array.from(r.cells).map(c => c.innerText)); }")


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (make test installs it)")
def test_a_row_opened_and_shown_in_the_browser(tmp_path, rendered_row, counted_row):
    from playwright.sync_api import sync_playwright

    from fruitapp.run.session import run_dir_for

    # the row was counted once for the session (tests/test_rows.py checks that count): the page
    # opens its saved counts, as it does for a dataset counted the day before
    shutil.copytree(counted_row, run_dir_for(rendered_row, tmp_path / "runs"))
    shots = ARTIFACTS or tmp_path
    shots.mkdir(parents=True, exist_ok=True)
    outside: list[str] = []
    with serve_dashboard(rendered_row.parent, tmp_path) as (url, _runs, _pid), sync_playwright() as p:
        browser, context, page = open_dashboard(p, url, outside)
        try:
            wait_for_page_state(page, "Opened the saved counts of this dataset.")
            page.get_by_role("tab", name="Dataset").click()
            listed = page.locator("table.fruitapp-trees")
            listed.wait_for(timeout=30_000)
            text = listed.inner_text()
            assert all(t in text for t in ("tree_01", "tree_02", "tree_03")) and "row row_01" in text, text
            page.get_by_role("tab", name="Counts").click()
            page.wait_for_function(f"() => ({TABLE})() !== null", timeout=30_000)
            rows = page.evaluate(TABLE)
            assert [r[0] for r in rows] == ["tree_01", "tree_02", "tree_03"], rows
            page.screenshot(path=str(shots / "row_counts.png"), full_page=True)

            page.get_by_role("tab", name="Tree view").click()
            picker = page.locator(".widget-dropdown").filter(has=page.locator("label", has_text=re.compile("^Tree$")))
            picker.locator("select").first.select_option(label="tree_02")
            page.get_by_text("It is a tree of the row row_01").wait_for(timeout=30_000)
            page.wait_for_timeout(1500)
            page.screenshot(path=str(shots / "row_tree_view.png"), full_page=True)

            page.get_by_role("tab", name="3D map").click()
            page.get_by_text("The whole row row_01 in 3D").wait_for(timeout=60_000)
            legend = page.locator(".fruitapp-map-legend").inner_text()
            assert all(f"counted on {t}" in legend for t in ("tree_01", "tree_02", "tree_03")), legend
            map_url = page.get_by_role("link", name="Open the map full-page").get_attribute("href")
            own = re.match(r"(http://[^/]+)/", page.url).group(1)  # the map comes through the page's own server
            assert shoot_map(context, own + map_url, shots / "row_map.png") > 5, "the 3D map drew a blank page"
            assert "Traceback" not in page.content()
            assert not outside, outside
        finally:
            browser.close()
