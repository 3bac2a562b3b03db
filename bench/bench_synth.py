"""Renderer speed: frames per second per preset at 960x720 and 1280x960 (scene building included).

    python -m bench synth [--frames 20]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench.common import stopwatch
from fruitapp.synth import preset, render_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args()
    print("| preset | size | frames | seconds | frames/s | true count |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for name in ("day", "night"):
        for width, height in ((960, 720), (1280, 960)):
            with tempfile.TemporaryDirectory() as tmp, stopwatch() as watch:
                counts = render_dataset(Path(tmp) / "d", preset(name, width=width, height=height), trees=1,
                                        frames=args.frames, seed=0)
            seconds = watch.seconds
            print(f"| {name} | {width}x{height} | {args.frames} | {seconds:.1f} | {args.frames / seconds:.1f} | "
                  f"{counts['tree_01']} |")


if __name__ == "__main__":
    main()
