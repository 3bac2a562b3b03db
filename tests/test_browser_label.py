"""The Label tab in a real browser, as a grower uses it: count with the shipped model, label two frames
(accept the model's guesses, add a fruit it missed, delete two it got wrong, with the mouse and the
keys), fine-tune a short run from the page, count with the new model, and see the counts change.
Screenshots go to $FRUITAPP_TEST_ARTIFACTS (or the test's tmp folder).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from browserkit import CHROMIUM, open_dashboard, serve_dashboard, wait_for_page_state

pytestmark = pytest.mark.browser

ARTIFACTS = Path(os.environ["FRUITAPP_TEST_ARTIFACTS"]) if os.environ.get("FRUITAPP_TEST_ARTIFACTS") else None
TABLE = ("() => { const t = document.querySelector('table.fruitapp-counts'); if (!t) return null;"
         " return Array.from(t.querySelectorAll('tbody tr:not(.fruitapp-note)')).map(r => Array.from(r.cells).map(c => c.innerText)); }")
CIRCLES = ("() => Array.from(document.querySelectorAll('.fruitapp-annotator circle')).map(c => ({x: +c.getAttribute('cx'),"
           " y: +c.getAttribute('cy'), r: +c.getAttribute('r'), label: c.classList.contains('label')}))")
FRAME_SIZE = ("() => { const s = document.querySelector('.fruitapp-annotator svg'); const b = s.getBoundingClientRect();"
              " const v = s.viewBox.baseVal; return {x: b.x, y: b.y, sx: b.width / v.width, sy: b.height / v.height,"
              " w: v.width, h: v.height}; }")


def _screen(page, x: float, y: float) -> tuple[float, float]:
    frame = page.evaluate(FRAME_SIZE)
    return frame["x"] + x * frame["sx"], frame["y"] + y * frame["sy"]


def _empty_spot(page) -> tuple[float, float]:
    """A point of the frame far from every circle (where a missed fruit would be added)."""
    frame, circles = page.evaluate(FRAME_SIZE), page.evaluate(CIRCLES)
    best, spot = -1.0, (frame["w"] / 2, frame["h"] / 2)
    for gx in range(1, 10):
        for gy in range(1, 10):
            x, y = frame["w"] * gx / 10, frame["h"] * gy / 10
            gap = min([((x - c["x"]) ** 2 + (y - c["y"]) ** 2) ** 0.5 - c["r"] for c in circles] or [1e9])
            if gap > best:
                best, spot = gap, (x, y)
    return spot


def _wait_circles(page, check: str, timeout: int = 30_000) -> None:
    page.wait_for_function(f"() => {{ const c = ({CIRCLES})(); return {check}; }}", timeout=timeout)


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (make test installs it)")
def test_label_fine_tune_and_recount_in_the_browser(tmp_path, rendered_orchard):
    from playwright.sync_api import sync_playwright

    data = tmp_path / "data"
    dataset = data / "small orchard"
    shutil.copytree(rendered_orchard, dataset)
    shots = ARTIFACTS or tmp_path
    shots.mkdir(parents=True, exist_ok=True)
    outside: list[str] = []
    with serve_dashboard(data, tmp_path) as (url, _runs, _pid), sync_playwright() as p:
        browser, context, page = open_dashboard(p, url, outside)
        try:
            wait_for_page_state(page, "Not counted yet")
            page.get_by_role("button", name="Count fruit").click()
            page.get_by_text("Counted.", exact=True).wait_for(timeout=240_000)
            page.wait_for_function(f"() => ({TABLE})() !== null", timeout=30_000)
            before = page.evaluate(TABLE)
            assert before and len(before) == 2, before

            page.get_by_role("tab", name="Label").click()
            _wait_circles(page, "c.length > 0 && c.every(x => !x.label)", timeout=60_000)  # the model's guesses
            guesses = page.evaluate(CIRCLES)
            page.screenshot(path=str(shots / "label_guesses.png"))
            # a missed fruit: one click on empty ground adds a label there
            x, y = _screen(page, *_empty_spot(page))
            page.mouse.click(x, y)
            _wait_circles(page, f"c.length === {len(guesses) + 1} && c.filter(x => x.label).length === 1")
            # a wrong guess: right-click deletes it
            first = guesses[0]
            page.mouse.click(*_screen(page, first["x"], first["y"]), button="right")
            _wait_circles(page, f"c.length === {len(guesses)}")
            if len(guesses) > 1:  # another: click selects (and accepts) it, Delete removes it
                second = guesses[1]
                page.mouse.click(*_screen(page, second["x"], second["y"]))
                _wait_circles(page, "c.filter(x => x.label).length === 2")
                page.keyboard.press("Delete")
                _wait_circles(page, f"c.length === {len(guesses) - 1}")
            page.keyboard.press("a")  # accept the rest
            _wait_circles(page, "c.every(x => x.label)")
            kept = len(page.evaluate(CIRCLES))
            page.get_by_text(f"{kept} labels, 0 guesses").wait_for(timeout=10_000)
            page.screenshot(path=str(shots / "label_edited.png"))
            page.keyboard.press("n")  # save, next frame (of the other tree)
            page.get_by_text("Labelled: 1 frame of 1 tree").wait_for(timeout=30_000)
            _wait_circles(page, "c.length > 0 && c.every(x => !x.label)")
            page.get_by_role("button", name="Accept all").click()
            _wait_circles(page, "c.every(x => x.label)")
            page.get_by_role("button", name="Save, next").click()
            page.get_by_text("Labelled: 2 frames of 2 trees").wait_for(timeout=30_000)
            svgs = sorted((dataset / "labels" / "circles").glob("*.svg"))
            assert len(svgs) == 2 and {s.name.split("__")[0] for s in svgs} == {"tree_01", "tree_02"}
            assert max(s.read_text().count("<circle") for s in svgs) >= 1
            assert kept in [s.read_text().count("<circle") for s in svgs]

            # a short fine-tune from the page, then count with the new model
            epochs = page.locator(".widget-inline-hbox:has-text('Training passes') input").first
            epochs.fill("1")
            epochs.press("Enter")
            page.get_by_role("button", name="Fine-tune").click()
            page.get_by_text("Epoch 1 of 1").wait_for(timeout=180_000)
            page.get_by_text("Done in").wait_for(timeout=180_000)
            page.locator("td", has_text="finetuned-").first.wait_for(timeout=10_000)  # before / after side by side
            page.screenshot(path=str(shots / "label_fine_tuned.png"), full_page=True)
            models = list((dataset / "models").glob("finetuned-*.pt"))
            assert len(models) == 1 and Path(str(models[0]) + ".card.md").is_file()
            page.wait_for_function("() => !document.body.innerText.includes('Starting...')", timeout=60_000)
            page.wait_for_function("() => Array.from(document.querySelectorAll('button')).some(b =>"
                                   " b.innerText.includes('Count fruit') && !b.disabled)", timeout=300_000)
            select = page.locator(".widget-inline-hbox:has-text('Count with') select").first
            select.select_option(label=select.locator("option", has_text="finetuned-").first.inner_text())
            page.get_by_role("button", name="Use and count").click()
            page.wait_for_function(f"(before) => {{ const t = ({TABLE})(); return t && t.length === 2 &&"
                                   " JSON.stringify(t) !== JSON.stringify(before); }", arg=before, timeout=300_000)
            after = page.evaluate(TABLE)
            assert [r[0] for r in after] == [r[0] for r in before] and after != before
            page.screenshot(path=str(shots / "label_recounted.png"))
            assert "Traceback" not in page.content()
            assert not outside, f"requests left this machine: {sorted(set(outside))[:5]}"
        except Exception:
            page.screenshot(path=str(shots / "label_failed.png"), full_page=True)  # what the user would have seen
            print((tmp_path / "voila.log").read_text()[-4000:])  # and what the kernel said
            raise
        finally:
            browser.close()
