"""Render the benchmark orchards and count them with the defaults: what the run-based benchmarks read.

    python -m bench orchards [--data /tmp/fruitapp-bench] [--presets day night] [--seeds 1 2 3]
                             [--trees 6] [--frames 50] [--size 960x720]

Datasets go to ``DATA/<preset>_s<seed>`` (``fruitapp synth``), their runs to ``DATA/runs/<preset>_s<seed>``
(``fruitapp count``). Both are kept: a second call with the same settings only checks them.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from bench.common import render_and_count

DEFAULT_DATA = Path(os.environ.get("TMPDIR", "/tmp")) / "fruitapp-bench"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--presets", nargs="+", default=["day", "night"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--trees", type=int, default=6)
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--size", default="960x720")
    args = parser.parse_args()
    render_and_count(args.data, args.presets, args.seeds, args.trees, args.frames, args.size)
    print(f"rendered and counted {len(args.presets) * len(args.seeds)} datasets in {args.data}")


if __name__ == "__main__":
    main()
