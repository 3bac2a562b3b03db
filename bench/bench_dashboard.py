"""Dashboard latency: a threshold change re-counts every tree from memory and redraws the charts, the
summary, the tree view and the 3D map (the kernel side; the browser's drawing is not included).

    python -m bench dashboard DATASET RUNS_DIR   (DATASET already counted into RUNS_DIR by the dashboard)
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from fruitapp.app.dashboard import Dashboard


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("runs_dir", type=Path)
    args = parser.parse_args()
    print("| 3D map | trees | threshold changes | median ms | max ms |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for show_map in (False, True):
        board = Dashboard(roots=[args.dataset.resolve().parent], runs_dir=args.runs_dir, show_map=show_map)
        board.open(str(args.dataset.resolve()))
        if board.controller.loaded is None:
            raise SystemExit(f"{args.dataset} has no finished run in {args.runs_dir}: press Count fruit first")
        times = []
        for k in range(12):
            start = time.perf_counter()
            board.thresholds.size_range.value = (0.3 + 0.05 * k, 4.0)
            times.append(1000 * (time.perf_counter() - start))
        print(f"| {'on' if show_map else 'off'} | {len(board.controller.views)} | {len(times)} | {statistics.median(times):.0f} | "
              f"{max(times):.0f} |")


if __name__ == "__main__":
    main()
