"""How far a probe frame's own fruit size runs from the median frame's, on data without a decoy:
the evidence for ``OUTLIER_IMAGE_RATIO``.

For each sequence (its 12 spread probe frames) and each folder of photos (16 spread images of one
size, as ``fruitapp detect`` picks them), the automatic scale is chosen as in a count, and at that
scale each image's upper-quartile blob radius is divided by the median image's. Prints the ratios,
sorted; images with under 3 blobs have none.

    python -m bench scale_outliers data_samples/demo/day data_samples/demo/night \\
        ../shared/data/applebbch81/images [--precision auto]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fruitapp.core.config import SegmentConfig
from fruitapp.inputs.frames import image_files, read_image
from fruitapp.run.stages import SCALE_PROBE_FRAMES
from fruitapp.segment.fruitsize import image_fruit_radius
from fruitapp.segment.infer import Segmenter, spread_sample


def ratios(segmenter: Segmenter, images: list[np.ndarray], target: float | None) -> tuple[float, list[float]]:
    scale, detections = segmenter.choose_scale(images, target=target)
    sizes = np.array([size for size in map(image_fruit_radius, detections) if size is not None])
    return scale, sorted((sizes / np.median(sizes)).round(2).tolist()) if len(sizes) else []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="a dataset, a sequence or a folder of photos")
    parser.add_argument("--precision", default="auto", choices=["auto", "float32", "bfloat16"])
    args = parser.parse_args()
    segmenter = Segmenter.from_config(SegmentConfig(precision=args.precision))
    print("| data | scale | images with a size | largest ratio | ratios to the median image |")
    print("| --- | ---: | ---: | ---: | --- |")
    for folder in args.folders:
        sequences = [folder] if (folder / "frames").is_dir() else sorted(p.parent for p in folder.glob("*/frames"))
        groups: list[tuple[str, list[np.ndarray], float | None]] = []
        for sequence in sequences:
            probes = spread_sample(image_files(sequence / "frames"), SCALE_PROBE_FRAMES)
            groups.append((f"{folder.name}/{sequence.name}", [read_image(p) for p in probes],
                           segmenter.sequence_target_radius))
        if not sequences:
            by_size: dict[tuple[int, ...], list[Path]] = {}
            for path in image_files(folder):
                by_size.setdefault(read_image(path).shape, []).append(path)
            for shape, paths in by_size.items():
                groups.append((f"{folder.parent.name}/{folder.name} ({shape[1]}x{shape[0]})",
                               [read_image(p) for p in spread_sample(paths)], segmenter.target_radius))
        for name, images, target in groups:
            scale, found = ratios(segmenter, images, target)
            print(f"| {name} | {scale:.3f} | {len(found)} of {len(images)} | {max(found, default=float('nan')):.2f} | "
                  f"{', '.join(f'{r:.2f}' for r in found)} |", flush=True)


if __name__ == "__main__":
    main()
