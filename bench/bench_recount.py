"""Re-count latency: every tree of finished runs re-counted from the in-memory cache (what the dashboard
does on a slider move) and through `fruitapp recount` (reads the cache, writes counts.csv).

    python -m bench recount RUN [RUN ...]
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from bench.common import per_call_ms
from fruitapp.core.config import CorrectConfig
from fruitapp.run.pipeline import recount
from fruitapp.run.session import LoadedRun


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    print("| run | trees | counted before correction | in memory (ms, median) | `recount` from disk (ms, median) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for run in args.runs:
        loaded = LoadedRun(run)
        configs = iter([CorrectConfig(size_min=0.3 + 0.02 * i) for i in range(args.repeat + 5)])
        in_memory = per_call_ms(lambda loaded=loaded, configs=configs: loaded.count(next(configs)), args.repeat, warmup=0, reduce=statistics.median_high)
        disk = per_call_ms(lambda run=run, configs=configs: recount(run, next(configs)), 5, warmup=0, reduce=statistics.median_high)
        views = loaded.count()
        counted = sum(v.result.uncorrected for v in views.values())
        print(f"| {run.name} | {len(views)} | {counted} | {in_memory:.1f} | {disk:.1f} |")


if __name__ == "__main__":
    main()
