"""Dashboard latency: a threshold change re-counts every tree from memory and redraws what is shown:
the Counts tab (always redrawn), and the tab the user looks at (the tree view, the 3D map and the
Yield tab redraw only while shown). The kernel side; the browser's drawing is not included.

    python -m bench dashboard DATASET RUNS_DIR   (DATASET already counted into RUNS_DIR by the dashboard)
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from fruitapp.app.dashboard import Dashboard

TABS = ("Counts", "Tree view", "3D map", "Yield")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("runs_dir", type=Path)
    args = parser.parse_args()
    board = Dashboard(roots=[args.dataset.resolve().parent], runs_dir=args.runs_dir, show_map=True)
    board.open(str(args.dataset.resolve()))
    if board.controller.loaded is None:
        raise SystemExit(f"{args.dataset} has no finished run in {args.runs_dir}: press Count fruit first")
    print("| tab shown | trees | threshold changes | median ms | max ms |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name in TABS:
        board.tabs.selected_index = next(i for i, t in enumerate(board.tabs_list) if t.title == name)
        board.thresholds.size_range.value = (0.25, 4.0)  # a first change outside the timing (the map's handles)
        times = []
        for k in range(12):
            start = time.perf_counter()
            board.thresholds.size_range.value = (0.3 + 0.05 * k, 4.0)
            times.append(1000 * (time.perf_counter() - start))
        print(f"| {name} | {len(board.controller.views)} | {len(times)} | {statistics.median(times):.0f} | {max(times):.0f} |")


if __name__ == "__main__":
    main()
