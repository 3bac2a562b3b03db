"""`fruitapp count`, `recount` and `split`: counting a dataset, re-counting a run from its cache, and a
whole-row video cut into trees."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from ..adapt.labelstore import with_dataset_model
from ..core.config import PRESETS, TRACK_METHODS, PipelineConfig
from ..core.errors import ConfigError
from ..core.printable import printable
from ..inputs.datasets import open_dataset
from ..inputs.frames import VideoSource
from ..metrics.tables import summary_text
from ..run.batch import count_trees
from ..run.pipeline import recount, wait_passively
from ..run.runfolder import RunFolder
from ..run.split import (
    blob_areas_per_frame,
    gaps_to_ranges,
    near_row_counts,
    read_ranges,
    write_dataset_from_video,
    write_trees_csv,
)
from .options import (
    EXIT_ERROR,
    add_device_option,
    add_threshold_options,
    base_config,
    config_from_args,
    print_warnings,
    progress_bar,
)


def cmd_count(args: argparse.Namespace) -> int:
    config = config_from_args(args, base_config(args))
    dataset = open_dataset(args.dataset)
    if not args.model:  # a model chosen for the dataset in the dashboard's Label tab counts it here too
        config, note = with_dataset_model(config, dataset.root)
        if note and not args.quiet:
            print(printable(note))  # names a model file in the dataset: any name
    overlap = args.overlap == "on"
    if overlap:
        wait_passively()
    progress = progress_bar(args)
    try:
        batch = count_trees(dataset, args.out, config, workers=args.workers, scheduler=args.scheduler,
                            retries=args.retries, trees=args.tree or None, force=args.force, overlap=overlap,
                            report=progress)
        results, failed = batch.results, batch.failed
    finally:
        progress.close()
    for tree, error in failed.items():
        print(f"{tree}: FAILED ({printable(error)})", file=sys.stderr)
    print_warnings(results)
    if not args.quiet:
        for r in results:
            print(f"{r.tree}: {r.corrected} (uncorrected {r.uncorrected}"
                  + (f", truth {r.ground_truth}" if r.ground_truth is not None else "") + ")"
                  + (f", {r.kg:g} kg, mean diameter {r.mean_diameter_mm:g} mm" if r.kg is not None
                     and r.mean_diameter_mm is not None else ""))
        run = RunFolder(args.out)
        print(summary_text(run.read_summary()))
        print(f"wrote {run.counts_path} and {run.summary_path.name}")
    return EXIT_ERROR if failed else 0


def cmd_recount(args: argparse.Namespace) -> int:
    run = RunFolder(args.run)
    run.read_info()  # not a run folder: say so before anything else
    config = config_from_args(args, run.read_config(default=PipelineConfig()))
    print_warnings(recount(run.path, config.correct, harvest=config.harvest,
                           note=lambda text: print(f"note: {printable(text)}", file=sys.stderr)))
    if not args.quiet:
        print(summary_text(run.read_summary()))
    return 0


def cmd_split(args: argparse.Namespace) -> int:
    """A whole row in one video -> a dataset with one sequence per tree."""
    if (args.out is None) == (not args.row):
        raise ConfigError("give --out DATASET (one folder per tree) or --row (trees.csv beside the video), not both")
    video = VideoSource(args.video)
    progress = progress_bar(args)
    try:
        if args.ranges:
            ranges = read_ranges(args.ranges, frames=len(video))
        else:
            from ..segment.infer import Segmenter  # lazy: torch is slow to import

            segment = PipelineConfig().segment
            if args.model:
                segment = dataclasses.replace(segment, model=str(args.model))
            segmenter = Segmenter.from_config(segment)

            def blob_areas(image):
                if segmenter.sequence_scale is None:  # one scale for the whole video, as for a sequence
                    segmenter.set_sequence_scale([image])
                return segmenter.detect(image).areas

            areas = blob_areas_per_frame(args.video, blob_areas, step=args.step, progress=progress)
            ranges = gaps_to_ranges(near_row_counts(areas), step=args.step, frames=len(video), trees=args.trees)
        if args.row:
            written = write_trees_csv(args.video, ranges, camera=args.camera)
        else:
            write_dataset_from_video(args.video, ranges, args.out, camera=args.camera, progress=progress)
            written = args.out
    finally:
        progress.close()
    if not args.quiet:
        for r in ranges:
            print(f"{r.tree}: frames {r.start}-{r.end - 1}")
        print(f"wrote {len(ranges)} trees to {written}")
    return 0


def add_parsers(sub, common) -> None:
    p = sub.add_parser("count", parents=[common], help="count the fruit of every tree of a dataset",
                       description="Run segmentation, tracking, SfM and correction on every tree of DATASET and "
                                   "write RUN/counts.csv and RUN/summary.json. Finished stages are cached in RUN: "
                                   "running again redoes only what changed.")
    p.add_argument("dataset", type=Path, metavar="DATASET", help="dataset folder, sequence folder or video file")
    p.add_argument("--out", required=True, type=Path, metavar="RUN", help="run folder (created if missing)")
    p.add_argument("--config", type=Path, metavar="JSON", help="a config file (see `fruitapp config`)")
    p.add_argument("--preset", choices=sorted(PRESETS), help="a named preset instead of --config (default: default)")
    p.add_argument("--model", type=Path, metavar="PATH|NAME", help="segmentation model from `fruitapp train`, or a "
                   "shipped one: fast (default: trained from scratch, 13-18 frames/s at 1280x960) or accurate "
                   "(pretrained encoder, trained on red and green apples: better on near, partly hidden and green "
                   "fruit, 5-6 frames/s) or apples (as fast, trained on red and green apples)")
    p.add_argument("--frame-step", type=int, metavar="N", help="use every N-th frame")
    add_device_option(p)
    p.add_argument("--tracker", choices=TRACK_METHODS, help="the tracker: paper (KLT + Kalman + Hungarian, the "
                   "default) or bytetrack (the trackers package's ByteTrack on the same detections)")
    p.add_argument("--tree", action="append", metavar="NAME", help="count only this tree (repeatable)")
    p.add_argument("--force", action="store_true", help="recompute every stage, ignoring the cache")
    p.add_argument("--overlap", choices=("on", "off"), default="on",
                   help="on (default): run a tree's SfM while the next tree is segmented, the same counts "
                        "sooner (3 trees: 35-40 s against 39-59 s on two cores); off: one tree after the other "
                        "(docs/BENCHMARKS.md)")
    g = p.add_argument_group("many trees at once (Dask)")
    g.add_argument("--workers", type=int, metavar="N",
                   help="count N trees in parallel on a local Dask cluster (default: one process, no Dask)")
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="send the trees to this Dask scheduler; RUN must be on storage its workers can reach")
    g.add_argument("--retries", type=int, default=1, metavar="N", help="retries of a failed tree (default 1)")
    add_threshold_options(p)
    p.set_defaults(func=cmd_count)

    p = sub.add_parser("recount", parents=[common], help="re-apply count thresholds to a finished run, from cache",
                       description="Re-count a run with new thresholds without re-running segmentation, tracking "
                                   "or SfM; rewrites RUN/counts.csv and RUN/summary.json.")
    p.add_argument("run", type=Path, metavar="RUN", help="a run folder written by `fruitapp count`")
    add_threshold_options(p)
    p.set_defaults(func=cmd_recount)

    p = sub.add_parser("split", parents=[common], help="split a whole-row video into one sequence per tree",
                       description="Write a dataset (one frames/ folder per tree) from a video of a whole row: at the "
                                   "frame ranges of --ranges (tree,start,end; 0-based, end exclusive), or "
                                   "automatically where the number of fruit per frame drops between trees.")
    p.add_argument("video", type=Path, metavar="VIDEO")
    p.add_argument("--out", type=Path, metavar="DATASET", help="dataset folder to create (must be empty)")
    p.add_argument("--row", action="store_true",
                   help="keep the video whole: write the trees found (or --ranges) as trees.csv beside it, so that "
                        "`fruitapp count` counts it as one row, each fruit once (instead of --out)")
    p.add_argument("--ranges", type=Path, metavar="CSV", help="tree,start,end rows; without it, split automatically")
    p.add_argument("--trees", type=int, metavar="N",
                   help="automatic split: the row has N trees (cut at the N-1 deepest dips of the fruit count)")
    p.add_argument("--step", type=int, default=2, metavar="N", help="automatic split: look at every N-th frame (default 2)")
    p.add_argument("--camera", type=Path, metavar="JSON", help="camera.json to copy into every tree")
    p.add_argument("--model", type=Path, metavar="PATH", help="segmentation model for the automatic split")
    p.set_defaults(func=cmd_split)
