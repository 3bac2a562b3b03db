"""How long labelling one frame takes in the Label tab, starting from the model's guesses.

Measured in two parts, on rendered frames (day and night apples) with about 30 fruit of the tree in
front, one per tree, each as the Label tab shows it (the shipped model's guesses at the frame's
automatic scale, small ones left out: ``tuning.SMALL_GUESS_FACTOR``, chosen on the demo's frames):

1. The work a careful user must do, counted against the renderer's truth (own-row fruit seen at least
   25%, ``gt/mot_gt.txt``): guesses with a true fruit's centre inside them, one per fruit, are kept
   (the A key accepts them all); the other guesses are deleted (a right-click each); missed fruit are
   added (a click each, two actions when the click lands in a guess that must first be shrunk).
   Its time is a keystroke-level-model estimate (Card, Moran and Newell): each correction is a mental
   step (1.35 s), a point (1.1 s) and a click (0.2 s); looking over each fruit once, 0.3 s (our
   assumption, not a KLM operator); A and N, a keystroke each (0.28 s).
2. The same actions done by a script in Chromium on the served page (right-clicks, clicks, A, N), to
   show they work as counted, with the time the page took to follow them and the circles saved.

    python -m bench labelling_time [--frames 6] [--data DATASET ...]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import DEMO, tests_module, truth_boxes
from fruitapp.adapt.labelstore import read_frame_labels
from fruitapp.inputs.datasets import open_dataset

MENTAL, POINT, CLICK, KEY, LOOK = 1.35, 1.1, 0.2, 0.28, 0.3
VISIBLE = 0.25
CIRCLES = ("() => Array.from(document.querySelectorAll('.fruitapp-annotator circle'))"
           ".map(c => [+c.getAttribute('cx'), +c.getAttribute('cy'), +c.getAttribute('r')])")


def truth(tree_folder: Path, frame: int) -> np.ndarray:
    return truth_boxes(tree_folder, VISIBLE).get(frame, np.zeros((0, 4)))


def plan(guesses: list[tuple[float, float, float]], boxes: np.ndarray) -> tuple[list[int], list[tuple], int]:
    """(guesses to delete, fruit to add as (x, y, r), adds that land inside a kept guess)."""
    kept, used = set(), set()
    for g, (x, y, _r) in sorted(enumerate(guesses), key=lambda item: item[1][2]):
        for k, (x1, y1, x2, y2) in enumerate(boxes):
            if k not in used and x1 <= x <= x2 and y1 <= y <= y2:
                kept.add(g)
                used.add(k)
                break
    delete = [g for g in range(len(guesses)) if g not in kept]
    add = [((b[0] + b[2]) / 2, (b[1] + b[3]) / 2, (b[2] - b[0] + b[3] - b[1]) / 4)
           for k, b in enumerate(boxes) if k not in used]
    inside = sum(any(np.hypot(x - guesses[g][0], y - guesses[g][1]) <= guesses[g][2] * 1.1 for g in kept)
                 for x, y, _ in add)
    return delete, add, inside


def pick_frames(folders: list[Path], count: int) -> list[tuple[Path, str, int]]:
    """(dataset, tree, frame) with about 30 own fruit in view, one per tree, the datasets in turn."""
    per_folder = []
    for folder in folders:
        picks = []
        for tree in sorted(p.name for p in folder.iterdir() if (p / "gt").is_dir()):
            frames = len(list((folder / tree / "frames").iterdir()))
            sizes = [(abs(len(truth(folder / tree, i)) - 30), i) for i in range(0, frames, 3)]
            picks.append((folder, tree, min(sizes)[1]))
        per_folder.append(picks)
    mixed = [p for group in zip(*per_folder) for p in group]
    return mixed[:count]


def main() -> None:
    from playwright.sync_api import sync_playwright

    browserkit = tests_module("browserkit")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--data", type=Path, nargs="+", default=[DEMO / "day", DEMO / "night"],
                        help="rendered datasets with gt/ (default: the demo, on which the settings were chosen)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        root = tmp / "data" / "frames to label"
        picks = pick_frames(args.data, args.frames)
        for k, (folder, tree, frame) in enumerate(picks):  # one tree a frame: the Label tab suggests each in turn
            target = root / f"f{k + 1}_{folder.name}_{tree}"
            (target / "frames").mkdir(parents=True)
            shutil.copy(sorted((folder / tree / "frames").iterdir())[frame], target / "frames" / "0001.jpg")
            shutil.copy(folder / tree / "camera.json", target / "camera.json")
        dataset = open_dataset(root)
        print("| frame | fruit (truth) | guesses | kept | deletes | adds (inside a guess) | KLM estimate s | "
              "page: actions | page s | saved circles |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        with browserkit.serve_dashboard(tmp / "data", tmp) as (url, _runs, _pid), sync_playwright() as p:
            browser = p.chromium.launch(executable_path=browserkit.CHROMIUM, headless=True, args=browserkit.ARGS)
            page = browser.new_page(viewport={"width": 1366, "height": 1200})
            page.goto(url, timeout=120_000)
            page.get_by_text("Not counted yet").wait_for(timeout=120_000)
            page.get_by_role("tab", name="Label").click()
            estimates = []
            for tree, (folder, demo_tree, frame) in zip(dataset.trees, picks):
                page.get_by_text(f"{tree}, frame 1 (not labelled yet)").wait_for(timeout=60_000)
                page.wait_for_function("() => document.querySelectorAll('.fruitapp-annotator circle.proposed').length"
                                       " > 0", timeout=60_000)
                guesses = [tuple(c) for c in page.evaluate(CIRCLES)]  # the guesses as the page shows them
                boxes = truth(folder / demo_tree, frame)
                delete, add, inside = plan(guesses, boxes)
                svg = page.locator(".fruitapp-annotator svg").bounding_box()
                scale = svg["width"] / dataset.sequence(tree).open().first_frame().image.shape[1]
                started, actions = time.perf_counter(), 0
                for g in sorted(delete, reverse=True):  # right-click each wrong guess
                    x, y, _ = guesses[g]
                    page.mouse.click(svg["x"] + x * scale, svg["y"] + y * scale, button="right")
                    actions += 1
                    page.wait_for_timeout(60)
                for x, y, _r in add:  # click each missed fruit (on ground free of circles)
                    circles = page.evaluate(CIRCLES)
                    if any(np.hypot(x - cx, y - cy) <= cr * 1.1 for cx, cy, cr in circles):
                        continue  # needs a shrink first: counted as two actions in the estimate
                    page.mouse.click(svg["x"] + x * scale, svg["y"] + y * scale)
                    actions += 1
                    page.wait_for_timeout(60)
                page.mouse.move(svg["x"] + 5, svg["y"] + 5)
                page.keyboard.press("a")
                page.keyboard.press("n")
                actions += 2
                deadline = time.time() + 30
                while read_frame_labels(root, tree, 0) is None and time.time() < deadline:
                    time.sleep(0.2)
                seconds = time.perf_counter() - started
                saved = len(read_frame_labels(root, tree, 0) or [])
                corrections = len(delete) + len(add) + inside
                estimate = LOOK * len(boxes) + corrections * (MENTAL + POINT + CLICK) + 2 * KEY
                estimates.append(estimate)
                print(f"| {folder.name} {demo_tree} frame {frame + 1} | {len(boxes)} | {len(guesses)} | "
                      f"{len(guesses) - len(delete)} | {len(delete)} | {len(add)} ({inside}) | {estimate:.0f} | "
                      f"{actions} | {seconds:.1f} | {saved} |", flush=True)
            browser.close()
        print(f"\nKLM estimate per frame: median {np.median(estimates):.0f} s, worst {max(estimates):.0f} s "
              "(target: under 60 s for 30 fruit).")


if __name__ == "__main__":
    main()
