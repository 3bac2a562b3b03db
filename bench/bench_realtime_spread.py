"""How far a cheaper count's trees scatter about every-frame SfM's, and what that scatter means for
a block of trees: the per-tree differences' mean (a bias) and spread, and the share of blocks of
that many trees an unbiased count with that spread would keep within 1% by chance alone.

    python -m bench realtime_spread EVERY_RUN PRESET_RUN [EVERY_RUN PRESET_RUN ...]
    python -m bench realtime_spread --work /tmp/fruitapp-bench-realtime [--cheaper realtime]

Each pair is two finished run folders of one dataset (``python -m bench realtime`` leaves them in
its ``--work`` folder as ``run_<block>_every`` and ``run_<block>_realtime``; ``--work`` pairs every
such folder with its ``--cheaper`` setting's); the corrected counts of their counts.csv are compared
tree by tree. Nothing is counted here.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np


def corrected_counts(run: Path) -> dict[str, int]:
    with open(run / "counts.csv", newline="", encoding="utf-8") as handle:
        return {row["tree"]: int(row["corrected"]) for row in csv.DictReader(handle)}


def within(limit: float, mean: float, spread: float) -> float:
    """The chance that a normal of this mean and standard deviation lies within +-``limit``."""
    if spread <= 0:
        return float(abs(mean) <= limit)
    scale = spread * math.sqrt(2)
    return 0.5 * (math.erf((limit - mean) / scale) - math.erf((-limit - mean) / scale))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="*", help="pairs: every-frame run, then the cheaper count's run")
    parser.add_argument("--work", type=Path, help="pair the run_*_every folders here with their --cheaper runs")
    parser.add_argument("--cheaper", default="realtime", help="with --work: the cheaper setting's name")
    parser.add_argument("--limit", type=float, default=1.0, help="the block's allowed change in %% (default 1)")
    args = parser.parse_args()
    if args.work:
        for every_run in sorted(args.work.glob("run_*_every")):
            cheap_run = every_run.with_name(every_run.name.removesuffix("_every") + f"_{args.cheaper}")
            if (every_run / "counts.csv").is_file() and (cheap_run / "counts.csv").is_file():
                args.runs += [every_run, cheap_run]
    if not args.runs or len(args.runs) % 2:
        parser.error("give the runs in pairs: every-frame run, then the cheaper count's run")
    print("| block | trees | every frame | cheaper | change | trees the same | largest tree move |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    moves, bases, blocks = [], [], []
    for every_run, cheap_run in zip(args.runs[::2], args.runs[1::2]):
        every, cheap = corrected_counts(every_run), corrected_counts(cheap_run)
        if set(every) != set(cheap):
            parser.error(f"{every_run} and {cheap_run} count different trees")
        trees = sorted(every)
        move = np.array([cheap[t] - every[t] for t in trees])
        base = np.array([every[t] for t in trees])
        moves.append(move)
        bases.append(base)
        blocks.append(len(trees))
        print(f"| {cheap_run.name} | {len(trees)} | {base.sum()} | {base.sum() + move.sum()} | "
              f"{100 * move.sum() / max(base.sum(), 1):+.2f}% | {int((move == 0).sum())} | {int(np.abs(move).max())} |")
    move, base = np.concatenate(moves), np.concatenate(bases)
    spread = float(move.std(ddof=1)) if len(move) > 1 else 0.0
    print(f"\nAll {len(move)} trees: {base.sum()} against {base.sum() + move.sum()} "
          f"({100 * move.sum() / base.sum():+.2f}%).")
    print(f"A tree moves by {move.mean():+.2f} fruit on average (standard error {spread / math.sqrt(len(move)):.2f}), "
          f"spread {spread:.2f} fruit ({100 * float(np.std(move / base, ddof=1)):.1f}% of its count).")
    size = int(round(np.mean(blocks)))
    fruit = float(base.mean()) * size
    block_spread = spread * math.sqrt(size)
    limit = args.limit / 100 * fruit
    print(f"A block of {size} trees ({fruit:.0f} fruit) then scatters by {block_spread:.1f} fruit "
          f"({100 * block_spread / fruit:.2f}%): within {args.limit:g}% by chance alone "
          f"{within(limit, 0.0, block_spread):.0%} of the time without a bias, "
          f"{within(limit, float(move.mean()) * size, block_spread):.0%} with the measured one.")


if __name__ == "__main__":
    main()
