"""No stale number on any tab: a seeded random walk of 16 steps a user takes (open another dataset,
count, reload, move the size floor), every tab checked after each step against the dataset open and
against the other tabs; then a count with the shipped accurate model and back to the fast one, which
reuses the fast model's kept stages (nothing segmented again) and shows its counts again.

Three datasets: a counted 2-tree orchard, and two lone trees never counted. Screenshots of the last
step's tabs go to $FRUITAPP_TEST_ARTIFACTS (or the test's tmp folder).
"""

from __future__ import annotations

import json
import os
import random
import re
import shutil
from pathlib import Path

import pytest
from browserkit import CHROMIUM, count_fruit, open_dashboard, serve_dashboard, type_caliper_mean, wait_for_page_state

pytestmark = pytest.mark.browser

ARTIFACTS = Path(os.environ["FRUITAPP_TEST_ARTIFACTS"]) if os.environ.get("FRUITAPP_TEST_ARTIFACTS") else None
STEPS = int(os.environ.get("WALK_STEPS", 16))
SEED = 7
TABLE = ("() => { const t = document.querySelector('table.fruitapp-counts'); if (!t || !t.offsetParent) return null;"
         " return Array.from(t.querySelectorAll('tbody tr:not(.fruitapp-note)')).map(r => Array.from(r.cells).map(c => c.innerText)); }")
BARS = ("() => { const p = Array.from(document.querySelectorAll('.js-plotly-plot'))"
        ".find(p => p.layout && p.layout.title && p.layout.title.text === 'Fruit per tree');"
        " return p ? Object.fromEntries(p.data.map(t => [t.name, Array.from(t.y || [])])) : null; }")
SHOWN_POINTS = ("() => Array.from(document.querySelectorAll('.js-plotly-plot')).filter(p => p.offsetParent)"
                ".reduce((n, p) => n + (p.data || []).reduce((m, t) => m + ((t.x || t.values || []).length), 0), 0)")
"""Points in the charts shown on the tab open: none on a dataset not counted."""
BROKEN_IMAGES = ("() => Array.from(document.querySelectorAll('img')).filter(i => i.offsetParent && i.complete"
                 " && i.naturalWidth === 0).length")
PICKED_TREE = ("() => { const l = Array.from(document.querySelectorAll('.widget-dropdown'))"
               ".find(d => d.offsetParent && d.querySelector('label') && d.querySelector('label').innerText.trim() === 'Tree');"
               " if (!l) return null; const s = l.querySelector('select'); return s.options[s.selectedIndex]?.text ?? null; }")
OPENED = re.compile(r"Not counted yet|Opened the saved counts of this dataset\.|^Counted\.$")


def _tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def _shown_on_tab(page, tab: str, script: str, where: str, what: str, arg=None, timeout: int = 30_000):
    """What ``script`` returns once it is truthy on ``tab``, read in the same look that found it. An
    open's late re-render of the tabs can hide or redraw the tab just clicked (on 2 busy cores, for
    longer than a wait): then the tab is clicked again, once, as a person would."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        return page.wait_for_function(script, arg=arg, timeout=timeout).json_value()
    except PlaywrightTimeout:
        shown = page.evaluate("() => document.querySelector('.lm-TabBar-tab.lm-mod-current, "
                              ".p-TabBar-tab.p-mod-current')?.innerText")
        print(f"{where}: {what} not shown within {timeout // 1000} s (tab shown: {shown}); the tab clicked again")
        _tab(page, tab)
        return page.wait_for_function(script, arg=arg, timeout=timeout).json_value()


def _open_dataset_name(page) -> str:
    return page.locator("select").first.evaluate("s => s.options[s.selectedIndex].text.replace(/\u00a0/g, ' ')")


def _settled(page) -> None:
    """The page has said what it opened or counted."""
    page.get_by_text(OPENED).first.wait_for(timeout=120_000)
    page.wait_for_timeout(400)


def _counted_with(page, model: str, before: str) -> None:
    """The provenance line over the Counts tab names the model just counted with, and the one before."""
    page.wait_for_function("([now, then]) => { const e = document.querySelector('.provenance');"
                           " return e && e.innerText.startsWith('Counted ') && e.innerText.includes("
                           "'with the shipped ' + now + ' model') && e.innerText.includes('the shipped ' + then"
                           " + ' model): '); }", arg=[model, before], timeout=300_000)
    page.get_by_text("Counted.", exact=True).wait_for(timeout=60_000)


def _counts_table(page) -> list[list[str]] | None:
    _tab(page, "Counts")
    page.wait_for_timeout(300)
    return page.evaluate(TABLE)


def _check_every_tab(page, trees: dict[str, list[str]], counted: bool, step: str) -> list[list[str]] | None:
    """Every tab shows the dataset open now, and nothing else: its counts (bars = table, the tree view's
    legend and the 3D map for the picked tree, kg for its trees, its trees on the Dataset tab) or, not
    counted, no number at all."""
    name = _open_dataset_name(page)
    mine, others = trees[name], {t for n, ts in trees.items() if n != name for t in ts} - set(trees[name])
    where = f"after {step} ({name})"
    _tab(page, "Counts")
    if counted:
        rows = _shown_on_tab(page, "Counts", f"(trees) => {{ const b = ({BARS})(), t = ({TABLE})(); return b && t &&"
                             " JSON.stringify(t.map(r => r[0])) === JSON.stringify(trees) &&"
                             " JSON.stringify(b['corrected count']) === JSON.stringify(t.map(r => +r[2])) &&"
                             " JSON.stringify(b['before correction']) === JSON.stringify(t.map(r => +r[1])) && t; }",
                             where, "the counts table and bars", arg=mine)
    else:
        page.get_by_text("Not counted yet").wait_for(timeout=30_000)
        page.wait_for_timeout(300)
        rows = None
        assert page.evaluate(TABLE) is None and page.evaluate(SHOWN_POINTS) == 0, where
        assert page.locator("table.fruitapp-summary").count() == 0, where

    _tab(page, "Fruit size")
    if counted:
        _shown_on_tab(page, "Fruit size", f"() => ({SHOWN_POINTS})() > 0", where, "the size charts")
    else:
        page.wait_for_timeout(300)
        assert page.evaluate(SHOWN_POINTS) == 0, where

    _tab(page, "Tree view")
    if counted:
        picked = _shown_on_tab(page, "Tree view", f"() => ({PICKED_TREE})()", where, "the tree picker")
        assert picked in mine, (where, picked)
        corrected = next(r[2] for r in rows if r[0] == picked)
        _shown_on_tab(page, "Tree view", "(n) => Array.from(document.querySelectorAll('.widget-checkbox'))"
                      ".some(b => b.offsetParent && b.innerText.trim() === n)", where, "the legend's count",
                      arg=f"counted ({corrected})")
        _shown_on_tab(page, "Tree view", "() => Array.from(document.querySelectorAll('img')).some(i => i.offsetParent"
                      " && i.naturalWidth > 0)", where, "the tree view's frame")
    else:
        page.wait_for_timeout(500)
        assert page.get_by_text(re.compile(r"^counted \(\d+\)$")).count() == 0, where
    assert page.evaluate(BROKEN_IMAGES) == 0, where

    _tab(page, "3D map")
    if counted:
        _shown_on_tab(page, "3D map", "(tree) => { const e = document.querySelector('.fruitapp-map-legend');"
                      " return e && e.offsetParent && e.innerText.startsWith(tree + ' in 3D:')"
                      " && /\\d+ counted/.test(e.innerText); }", where, "the 3D map's legend", arg=picked, timeout=60_000)
    else:
        page.wait_for_timeout(300)
        assert not page.locator(".fruitapp-map-legend").first.is_visible() if page.locator(
            ".fruitapp-map-legend").count() else True, where

    _tab(page, "Yield")
    if counted:
        _shown_on_tab(page, "Yield", "() => { const e = document.querySelector('.fruitapp-yield'); const t = e &&"
                      " e.offsetParent ? e.innerText : (document.body.innerText.includes("
                      "'The 3D model has no unit yet') ? 'no unit' : null); return t; }", where, "the yield")
        shown = page.locator(".fruitapp-yield")
        if shown.count() and shown.first.is_visible():
            sized = int(re.search(r"kg on (\d+) tree", shown.first.inner_text()).group(1))
            assert 1 <= sized <= len(mine), (where, shown.first.inner_text())
    else:
        page.get_by_text("Sizes and yield appear here once the fruit are counted.").wait_for(timeout=30_000)

    _tab(page, "Dataset")
    listed = page.locator("table.fruitapp-trees")
    listed.first.wait_for(timeout=30_000)
    text = listed.first.inner_text()
    assert all(t in text for t in mine) and not any(t in text for t in others), (where, text)
    assert "Traceback" not in page.content(), where
    return rows


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (make test installs it)")
def test_no_stale_number_on_any_tab_through_a_random_walk(tmp_path, rendered_orchard, counted_orchard):
    from playwright.sync_api import sync_playwright

    from fruitapp.run.session import run_dir_for

    data = tmp_path / "data"
    shutil.copytree(rendered_orchard, data / "a small orchard")
    shutil.copytree(rendered_orchard / "tree_01", data / "b first tree" / "tree_01")
    shutil.copytree(rendered_orchard / "tree_02", data / "c second tree" / "tree_02")
    run = run_dir_for(data / "a small orchard", tmp_path / "runs")
    shutil.copytree(counted_orchard, run)  # counted the day before: the page opens its saved counts
    info = json.loads((run / "run.json").read_text())
    info["dataset"] = str((data / "a small orchard").resolve())
    (run / "run.json").write_text(json.dumps(info))
    # a caliper sample of one tree: a mean typed on the page sizes only the other
    (data / "a small orchard" / "calipers.csv").write_text("tree,diameter_mm\ntree_01,70\ntree_01,74\n")
    trees = {"a small orchard": ["tree_01", "tree_02"], "b first tree": ["tree_01"], "c second tree": ["tree_02"]}
    counted = {"a small orchard"}
    saved: dict[str, list[list[str]]] = {}  # the table each counted dataset opens with
    shots = ARTIFACTS or tmp_path
    shots.mkdir(parents=True, exist_ok=True)
    outside: list[str] = []
    walk = random.Random(SEED)
    taken: list[str] = []
    with serve_dashboard(data, tmp_path) as (url, _runs, _pid), sync_playwright() as p:
        browser, context, page = open_dashboard(p, url, outside)
        try:
            wait_for_page_state(page, "fruitapp: fruit counts per tree")
            _settled(page)
            saved["a small orchard"] = _check_every_tab(page, trees, True, "the first load")
            for k in range(STEPS):
                name = _open_dataset_name(page)
                moves = ["open", "open", "reload", "count"] + (["size floor"] * 2 if name in counted else [])
                move = walk.choice(moves)
                if move == "open":
                    target = walk.choice([n for n in trees if n != name])
                    page.locator("select").first.select_option(label=target)
                    page.wait_for_function("(t) => document.querySelector('select').selectedOptions[0].text.replace(/\u00a0/g, ' ') === t",
                                           arg=target)
                    _settled(page)
                    move = f"open {target}"
                elif move == "reload":
                    page.reload(timeout=90_000)
                    wait_for_page_state(page, "fruitapp: fruit counts per tree")
                    _settled(page)
                elif move == "count":
                    _tab(page, "Counts")
                    count_fruit(page)
                    counted.add(name)
                    saved.pop(name, None)  # counted at the rules set now: it opens with these from now on
                else:  # the size floor one step up, with the arrow key
                    _tab(page, "Counts")
                    before = page.evaluate(TABLE)
                    handle = page.locator(".noUi-target:has(.noUi-handle-upper) .noUi-handle-lower").first
                    handle.focus()
                    for _ in range(4):
                        page.keyboard.press("ArrowRight")
                    page.wait_for_timeout(1500)
                    move = f"size floor up (table {'changed' if page.evaluate(TABLE) != before else 'unchanged'})"
                taken.append(move)
                name = _open_dataset_name(page)
                try:
                    rows = _check_every_tab(page, trees, name in counted, f"step {k + 1}: {move}")
                except Exception:  # what the page showed, for whoever reads the failure
                    page.screenshot(path=str(shots / "walk_failed.png"), full_page=True)
                    print(f"failed at step {k + 1} ({move}) of the walk: {'; '.join(taken)}")
                    raise
                if move.startswith(("open", "reload")) and name in saved:
                    assert rows == saved[name], (f"step {k + 1}: {move}", rows, saved[name], taken)
                # a count, or rules tuned, is what the dataset opens with from now on (page.json keeps them)
                if move == "count" or move.startswith("size") or name not in saved and rows is not None:
                    saved[name] = rows
            print("the walk:", "; ".join(taken))
            # seed 7's first 16 steps: a reload, opens of all three datasets, a count of a dataset counted
            # just before (the second of two in a row), and size-floor moves on counted datasets
            assert STEPS < 16 or (any(m.startswith("open") for m in taken) and "reload" in taken
                                  and taken.count("count") >= 2 and any(m.startswith("size") for m in taken)), taken
            for tab in ("Counts", "Tree view", "3D map", "Yield", "Dataset"):
                _tab(page, tab)
                page.wait_for_timeout(800)
                page.screenshot(path=str(shots / f"walk_{tab.lower().replace(' ', '_')}.png"), full_page=True)

            # count with a second model and back: the first model's stages are reused, its counts shown again
            page.locator("select").first.select_option(label="a small orchard")
            _settled(page)
            _tab(page, "Counts")  # its own table: a "Counted." left by the walk's last count can pass for _settled
            fast_rows = _shown_on_tab(page, "Counts", f"(trees) => {{ const t = ({TABLE})(); return t &&"
                                      " JSON.stringify(t.map(r => r[0])) === JSON.stringify(trees) && t; }",
                                      "opening a small orchard again", "its counts", arg=trees["a small orchard"])
            detections = run / "trees" / "tree_01" / "detections.done.json"  # the segmentation's record
            fast_record = detections.read_text()
            _tab(page, "Label")
            picker = page.locator(".widget-dropdown").filter(has=page.locator("label", has_text="Count with"))
            picker.locator("select").first.wait_for(timeout=60_000)
            picker.locator("select").first.select_option(label="accurate: the shipped model with a pretrained encoder")
            page.get_by_role("button", name="Use and count").click()
            _counted_with(page, "accurate", "fast")
            accurate_rows = _check_every_tab(page, trees, True, "counting with the accurate model")
            assert detections.read_text() != fast_record  # segmented again, with the other model
            _tab(page, "Label")
            picker.locator("select").first.select_option(label="fast: the shipped red-apple model (default)")
            page.get_by_role("button", name="Use and count").click()
            _counted_with(page, "fast", "accurate")
            assert _check_every_tab(page, trees, True, "back to the fast model") == fast_rows, (fast_rows, accurate_rows)
            assert detections.read_text() == fast_record  # its kept output restored, not computed again

            # a caliper mean typed over calipers.csv: the page says which tree it sizes, and it sizes only that one
            _tab(page, "Yield")
            page.get_by_text("1 of 2 trees have their own caliper sample in calipers.csv").wait_for(timeout=30_000)
            type_caliper_mean(page, "80", trees=2)
            assert "sizes only the other 1 (tree_02)" in page.inner_text("body")
            rows = _counts_table(page)
            heads = page.evaluate("() => Array.from(document.querySelectorAll('table.fruitapp-counts thead th'))"
                                  ".map(h => h.innerText.replace(/[\u25b2\u25bc]/g, '').trim())")
            diameters = [r[heads.index("mean diameter (mm)")] for r in rows]
            assert diameters == ["72.0", "80.0"], (heads, rows)
            page.screenshot(path=str(shots / "walk_calipers.png"), full_page=True)
            assert not outside, f"requests left this machine: {sorted(set(outside))[:5]}"
        finally:
            browser.close()
