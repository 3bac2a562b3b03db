"""Four per-frame costs behind the real-time preset, each against its alternative:

1. the automatic scale's search: all 12 probe frames at every look (the default) against 4 that
   search and 12 that confirm (``segment.scale_search_frames = 4``, the realtime preset), per tree;
2. a fruit-focused image: the background filled by numpy's broadcast against a tiled row (fruitapp's);
3. torch's OpenMP waits, spinning (torch's default) or passive (what ``fruitapp count`` and the
   dashboard's kernels set), for
   segmentation alone and for a training step, each in a fresh process (the policy is read once;
   ``--repeats 0`` skips it);
4. the network input's shrink by less than 2x: by pixel areas (the default) or bilinearly
   (``segment.linear_shrink``, the realtime preset), and how far their pixels differ.

    python -m bench frame_costs [--preset day] [--frames 30] [--trees 3] [--seed 52]
                                [--parts scale focused shrink omp] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import child_json, per_call_ms, rendered_orchard, with_omp_policy

CHILD = """
import json, sys, time
import cv2, numpy as np, torch
from fruitapp.core.config import PipelineConfig
from fruitapp.segment.infer import Segmenter
from fruitapp.segment.model import FCN8s
segmenter = Segmenter.from_config(PipelineConfig().segment)
frame = cv2.imread(sys.argv[1])
segmenter.detect(frame, 1.0)
started = time.perf_counter()
for _ in range(15):
    segmenter.detect(frame, 1.0)
detect_ms = (time.perf_counter() - started) / 15 * 1000
torch.manual_seed(0)
torch.set_num_threads(2)
model = FCN8s(width=0.125, stem="strided")
optimiser = torch.optim.Adam(model.parameters())
x, y = torch.rand(8, 3, 256, 256), torch.randint(0, 2, (8, 256, 256))
def step():
    optimiser.zero_grad()
    torch.nn.functional.cross_entropy(model(x), y).backward()
    optimiser.step()
step()
started = time.perf_counter()
for _ in range(10):
    step()
print(json.dumps({"detect_ms": detect_ms, "train_ms": (time.perf_counter() - started) / 10 * 1000}))
"""


def scale_search(data: Path) -> None:
    import dataclasses

    from fruitapp.core.config import PipelineConfig
    from fruitapp.inputs.frames import image_files, read_image
    from fruitapp.run.stages import SCALE_PROBE_FRAMES
    from fruitapp.segment import infer

    segmenter = infer.Segmenter.from_config(PipelineConfig().segment)
    every_look = segmenter.config
    detect = segmenter._detect_at
    looks: list[tuple[float, float]] = []

    def timed(image, scale):
        started = time.perf_counter()
        found = detect(image, scale)
        looks.append((scale, time.perf_counter() - started))
        return found

    segmenter._detect_at = timed
    print("| tree | search | chosen scale | probe detections | seconds | of them at the chosen scale (kept) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for tree in sorted(p for p in data.iterdir() if p.is_dir()):
        probes = [read_image(f) for f in infer.spread_sample(image_files(tree / "frames"), SCALE_PROBE_FRAMES)]
        camera = json.loads((tree / "camera.json").read_text())
        focal = (camera["fx"] + camera["fy"]) / 2  # the camera bounds the scale, as in the stage
        for label, searching in ((f"{SCALE_PROBE_FRAMES} probes at every look (the default)", 0),
                                 ("4 search, 12 confirm (realtime)", 4)):
            segmenter.config = dataclasses.replace(every_look, scale_search_frames=searching)
            looks.clear()
            scale, _ = segmenter.set_sequence_scale(probes, focal_px=focal)
            kept = sum(t for s, t in looks if s == scale)
            print(f"| {tree.name} | {label} | {scale:.3f} | {len(looks)} | {sum(t for _, t in looks):.2f} | "
                  f"{kept:.2f} |", flush=True)


def fruit_focused_cost(data: Path) -> None:
    from fruitapp.core.config import SfmConfig
    from fruitapp.inputs.frames import image_files, read_image
    from fruitapp.sfm.fruitfocus import fruit_focused

    frame = read_image(image_files(next(p for p in sorted(data.iterdir()) if p.is_dir()) / "frames")[0])
    rng = np.random.default_rng(0)
    corners = rng.uniform(0, min(frame.shape[:2]) - 40, (60, 2))
    boxes = np.column_stack([corners, corners + 40])
    colour = np.array([40.0, 90.0, 60.0])

    def per_call(make) -> float:
        return per_call_ms(make, 20, reduce=np.mean)

    def broadcast_fill():
        back = np.empty_like(frame)
        back[:] = colour.astype(frame.dtype)
        return back

    def tiled_fill():
        return np.tile(np.tile(colour.astype(frame.dtype), frame.shape[1]), (frame.shape[0], 1)).reshape(frame.shape)

    size = f"{frame.shape[1]}x{frame.shape[0]}"
    print(f"\n| {size} frame, 60 fruit boxes | ms |\n| --- | ---: |")
    print(f"| background filled by numpy's broadcast | {per_call(broadcast_fill):.1f} |")
    print(f"| background filled by a tiled row (fruitapp's) | {per_call(tiled_fill):.1f} |")
    print(f"| the whole fruit-focused image | {per_call(lambda: fruit_focused(frame, boxes, colour, SfmConfig())):.1f} |")


def shrink_cost(data: Path) -> None:
    from fruitapp.inputs.frames import image_files, read_image

    frame = read_image(image_files(next(p for p in sorted(data.iterdir()) if p.is_dir()) / "frames")[0])
    height, width = frame.shape[:2]
    print(f"\n| {width}x{height} frame shrunk to | by pixel areas, ms | bilinearly, ms | "
          "largest difference (grey levels) | pixels differing by more than 8 |\n| --- | ---: | ---: | ---: | ---: |")
    for scale in (0.975, 0.8, 0.6):
        size = (int(round(width * scale / 8)) * 8, int(round(height * scale / 8)) * 8)
        timings, shrunk = [], []
        for interpolation in (cv2.INTER_AREA, cv2.INTER_LINEAR):
            cv2.resize(frame, size, interpolation=interpolation)
            started = time.perf_counter()
            for _ in range(30):
                out = cv2.resize(frame, size, interpolation=interpolation)
            timings.append((time.perf_counter() - started) / 30 * 1000)
            shrunk.append(out.astype(np.int16))
        difference = np.abs(shrunk[0] - shrunk[1])
        print(f"| {size[0]}x{size[1]} ({scale}x) | {timings[0]:.1f} | {timings[1]:.1f} | {difference.max()} | "
              f"{(difference.max(axis=2) > 8).mean():.2%} |")


def omp_waits(data: Path, repeats: int) -> None:
    from fruitapp.inputs.frames import image_files

    tree = next(p for p in sorted(data.iterdir()) if p.is_dir())
    frame = image_files(tree / "frames")[len(image_files(tree / "frames")) // 2]
    print("\n| OpenMP waits | segmentation of one frame, ms | training step (8 x 256 px), ms |\n| --- | --- | --- |")
    for label, policy in (("spinning (torch's default)", None), ("passive", "PASSIVE")):
        runs = [child_json(CHILD, frame, env=with_omp_policy(policy)) for _ in range(repeats)]
        detect = ", ".join(f"{r['detect_ms']:.0f}" for r in runs)
        train = ", ".join(f"{r['train_ms']:.0f}" for r in runs)
        print(f"| {label} | {detect} | {train} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="day")
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--trees", type=int, default=3)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--seed", type=int, default=52)
    parser.add_argument("--repeats", type=int, default=2, help="fresh processes per OpenMP policy (0: skip)")
    parser.add_argument("--parts", nargs="+", default=["scale", "focused", "shrink", "omp"],
                        choices=["scale", "focused", "shrink", "omp"], help="which measurements to make")
    parser.add_argument("--work", type=Path, default=Path("/tmp/fruitapp-bench-frame-costs"))
    args = parser.parse_args()
    data = rendered_orchard(args.work, args.preset, args.size, args.trees, args.frames, args.seed)
    print(f"{args.trees} rendered {args.preset} trees at {args.size}, seed {args.seed}\n")
    if "scale" in args.parts:
        scale_search(data)
    if "focused" in args.parts:
        fruit_focused_cost(data)
    if "shrink" in args.parts:
        shrink_cost(data)
    if args.repeats and "omp" in args.parts:
        omp_waits(data, args.repeats)


if __name__ == "__main__":
    main()
