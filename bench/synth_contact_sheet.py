"""Contact sheet of rendered frames with the truth boxes drawn (green: counted target fruit, yellow:
target fruit under the visibility rule in this frame).

    python -m bench synth_contact_sheet DATASET --out sheet.png [--tree tree_01] [--frames 6]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--tree", default=None)
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--width", type=int, default=640, help="width of each cell")
    args = parser.parse_args()
    trees = [args.dataset / args.tree] if args.tree else sorted(p for p in args.dataset.iterdir() if (p / "gt").is_dir())
    rows = []
    for tree in trees:
        frames = sorted((tree / "frames").glob("*.jpg"))
        mot = np.loadtxt(tree / "gt" / "mot_gt.txt", delimiter=",", ndmin=2)
        picks = np.linspace(0, len(frames) - 1, args.frames).round().astype(int)
        cells = []
        for k in picks:
            image = cv2.imread(str(frames[k]))
            for row in mot[mot[:, 0] == k + 1]:
                x, y, w, h, vis = *row[2:6], row[8]
                colour = (0, 255, 0) if vis >= 0.3 else (0, 220, 255)
                cv2.rectangle(image, (int(x), int(y)), (int(x + w), int(y + h)), colour, 1)
            scale = args.width / image.shape[1]
            cell = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            cv2.putText(cell, f"{tree.name} #{k + 1}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
            cells.append(cell)
        rows.append(np.hstack(cells))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), np.vstack(rows))
    print(args.out)


if __name__ == "__main__":
    main()
