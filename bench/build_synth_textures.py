"""Cut the renderer's textures from the real tiles in ../shared/data (run once; the output is committed).

Fruit: square crops around labelled boxes (large, well inside the tile), resized to 64 px, with an
alpha disc inscribed in the box. Foliage: 128 px patches that overlap no box and hold almost no red or
yellow-green fruit colour (unlabelled fruit of the row behind must not become "leaves"). Only trees of
the training split are used, so renders never show the held-out test trees. Output, in
fruitapp/synth/assets/: ``fruit_<kind>.png`` (RGBA atlas, 64 px cells), ``foliage.jpg`` (128 px cells)
and ATTRIBUTION.md.

    python -m bench build_synth_textures [--shared ../shared/data]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from bench.common import REPO, SHARED, held_out_trees
from fruitapp.segment.labels import load_labelled_images
from fruitapp.segment.samples import group_of

ASSETS = REPO / "fruitapp" / "synth" / "assets"
FRUIT_CELL, FOLIAGE_CELL = 64, 128


def fruit_mask_fraction(bgr: np.ndarray, pear: bool) -> float:
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    red = ((h < 10) | (h > 165)) & (s > 90) & (v > 50)
    if pear:
        red |= (h > 20) & (h < 32) & (s > 80) & (v > 120)
    return float(red.mean())


def clear_fruit(crop: np.ndarray, kind: str) -> bool:
    """The crop shows the fruit itself, not a leaf over it: the renderer's truth counts every pixel of
    the disc as fruit, so crops with occluders (or, for red apples, unripe green ones) are left out."""
    if kind != "apple":
        return True
    yy, xx = np.mgrid[:FRUIT_CELL, :FRUIT_CELL] + 0.5
    disc = np.hypot(xx - FRUIT_CELL / 2, yy - FRUIT_CELL / 2) < 0.8 * FRUIT_CELL / 2
    hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
    red = ((hsv[..., 0] < 12) | (hsv[..., 0] > 160)) & (hsv[..., 1] > 70)
    return float(red[disc].mean()) >= 0.6


def cut_fruit(items, count: int, rng: np.random.Generator, kind: str) -> list[np.ndarray]:
    crops = []
    order = rng.permutation(len(items))
    for index in order:
        item = items[index]
        image = cv2.imread(str(item.image_path))
        h, w = image.shape[:2]
        for x0, y0, x1, y1 in item.labels.boxes:
            bw, bh = x1 - x0, y1 - y0
            if min(bw, bh) < 40 or max(bw, bh) > 1.4 * min(bw, bh) or x0 < 2 or y0 < 2 or x1 > w - 2 or y1 > h - 2:
                continue
            side = max(bw, bh)
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            a, b = int(round(cx - side / 2)), int(round(cy - side / 2))
            crop = image[max(b, 0):b + int(side), max(a, 0):a + int(side)]
            if crop.shape[0] < side - 1 or crop.shape[1] < side - 1:
                continue
            crop = cv2.resize(crop, (FRUIT_CELL, FRUIT_CELL), interpolation=cv2.INTER_AREA)
            if not clear_fruit(crop, kind):
                continue
            yy, xx = np.mgrid[:FRUIT_CELL, :FRUIT_CELL] + 0.5
            r = np.hypot(xx - FRUIT_CELL / 2, yy - FRUIT_CELL / 2) / (FRUIT_CELL / 2)
            alpha = np.clip((1.0 - r) * FRUIT_CELL / 2 / 1.5 + 0.5, 0, 1)  # 1.5 px feather at the rim
            crops.append(np.dstack([crop, (alpha * 255).astype(np.uint8)]))
            if len(crops) >= count:
                return crops
    return crops


def cut_foliage(items, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    patches = []
    for index in rng.permutation(len(items)):
        item = items[index]
        image = cv2.imread(str(item.image_path))
        h, w = image.shape[:2]
        boxes = item.labels.boxes
        for _ in range(20):
            x, y = int(rng.integers(0, w - FOLIAGE_CELL)), int(rng.integers(0, h - FOLIAGE_CELL))
            if len(boxes) and np.any((boxes[:, 0] < x + FOLIAGE_CELL + 8) & (boxes[:, 2] > x - 8)
                                     & (boxes[:, 1] < y + FOLIAGE_CELL + 8) & (boxes[:, 3] > y - 8)):
                continue
            patch = image[y:y + FOLIAGE_CELL, x:x + FOLIAGE_CELL]
            hsv = cv2.cvtColor(patch, cv2.COLOR_BGR2HSV)
            green = ((hsv[..., 0] > 30) & (hsv[..., 0] < 90) & (hsv[..., 1] > 50)).mean()
            sky = ((hsv[..., 2] > 190) & (hsv[..., 1] < 60)).mean()
            if fruit_mask_fraction(patch, pear=True) > 0.002 or green < 0.35 or sky > 0.01 or patch.std() < 22:
                continue
            patches.append(patch)
            if len(patches) >= count:
                return patches
    return patches


def atlas(cells: list[np.ndarray], columns: int) -> np.ndarray:
    rows = -(-len(cells) // columns)
    h, w, c = cells[0].shape
    sheet = np.zeros((rows * h, columns * w, c), np.uint8)
    for i, cell in enumerate(cells):
        r, q = divmod(i, columns)
        sheet[r * h:(r + 1) * h, q * w:(q + 1) * w] = cell
    return sheet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=SHARED)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    ASSETS.mkdir(parents=True, exist_ok=True)
    apples = load_labelled_images(args.shared / "applebbch81" / "images", args.shared / "applebbch81" / "labels")
    trees = sorted({group_of(i.image_path) for i in apples})
    held_out = held_out_trees(trees)  # the shipped model's test trees: renders never show them
    apples = [i for i in apples if group_of(i.image_path) not in held_out]
    pears = load_labelled_images(args.shared / "pear640" / "images", args.shared / "pear640" / "labels")
    fruit = {"apple": cut_fruit(apples, 96, rng, "apple"), "pear": cut_fruit(pears, 48, rng, "pear")}
    for kind, crops in fruit.items():
        cv2.imwrite(str(ASSETS / f"fruit_{kind}.png"), atlas(crops, 12), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"fruit_{kind}.png: {len(crops)} crops")
    foliage = cut_foliage(apples + pears, 48, rng)
    cv2.imwrite(str(ASSETS / "foliage.jpg"), atlas(foliage, 8), [cv2.IMWRITE_JPEG_QUALITY, 90])
    print(f"foliage.jpg: {len(foliage)} patches")


if __name__ == "__main__":
    main()
