"""Re-count latency: every tree of finished runs re-counted from the in-memory cache (what the dashboard
does on a slider move) and through `fruitapp recount` (reads the cache, writes counts.csv).

    python bench/bench_recount.py RUN [RUN ...]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from fruitapp.core.config import CorrectConfig
from fruitapp.run.pipeline import recount
from fruitapp.run.session import LoadedRun


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    print("| run | trees | counted tracks | in memory (ms, median) | `recount` from disk (ms, median) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for run in args.runs:
        loaded = LoadedRun(run)
        configs = [CorrectConfig(size_min=0.3 + 0.02 * i) for i in range(args.repeat)]
        times = []
        for c in configs:
            start = time.perf_counter()
            views = loaded.count(c)
            times.append(1000 * (time.perf_counter() - start))
        disk = []
        for c in configs[:5]:
            start = time.perf_counter()
            recount(run, c)
            disk.append(1000 * (time.perf_counter() - start))
        times.sort()
        disk.sort()
        tracks = sum(v.result.uncorrected for v in views.values())
        print(f"| {run.name} | {len(views)} | {tracks} | {times[len(times) // 2]:.1f} | {disk[len(disk) // 2]:.1f} |")


if __name__ == "__main__":
    main()
