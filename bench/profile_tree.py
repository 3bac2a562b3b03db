"""Where one tree's count spends its time, without SfM: cProfile of ``count_dataset`` on one tree,
the functions with the most time of their own first.

    python -m bench profile_tree DATASET [--tree tree_01] [--preset realtime] [--top 18]

Run with ``OMP_WAIT_POLICY=PASSIVE`` to profile as ``fruitapp count`` runs (its overlapped counts set it).
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import tempfile
from pathlib import Path

from fruitapp.core.config import PRESETS, preset
from fruitapp.run.pipeline import count_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--tree", default="tree_01")
    parser.add_argument("--preset", default="realtime", choices=sorted(PRESETS))
    parser.add_argument("--top", type=int, default=18)
    args = parser.parse_args()
    config = preset(args.preset)
    config = dataclasses.replace(config, sfm=dataclasses.replace(config.sfm, enabled=False))
    run = Path(tempfile.mkdtemp(prefix="profile-tree-"))
    profile = cProfile.Profile()
    profile.enable()
    count_dataset(args.dataset, run, config, trees=[args.tree])
    profile.disable()
    pstats.Stats(profile).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
