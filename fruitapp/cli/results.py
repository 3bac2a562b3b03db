"""`fruitapp evaluate` and `export-tracks`: a run's counts scored against ground truth, its tracks as
MOTChallenge files and annotated frames."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from ..core.errors import FruitappError
from ..count.counting import fruit_tracks
from ..inputs.datasets import open_dataset, read_ground_truth
from ..metrics.counts import summarize
from ..metrics.mot import read_mot, tracking_metrics, tracks_to_rows, write_mot
from ..metrics.tables import paper_table_markdown, summary_text
from ..run.runfolder import RunFolder
from ..run.session import LoadedRun
from ..views.draw import export_annotated


def cmd_evaluate(args: argparse.Namespace) -> int:
    run = RunFolder(args.run)
    results = run.read_counts()
    if args.ground_truth:
        truth = read_ground_truth(args.ground_truth, known_trees=None)
        results = [dataclasses.replace(r, ground_truth=truth.get(r.tree)) for r in results]
    summary = summarize(results)
    tracking = _tracking_metrics(run) if (args.markdown or args.json) else {}
    if tracking:
        summary["tracking"] = tracking
    if args.json:
        print(json.dumps(summary, indent=2))
    elif args.markdown:
        print(paper_table_markdown(summary, results, tracking))
    else:
        print(summary_text(summary))
    if args.write:
        if not args.ground_truth:
            raise FruitappError("--write needs --ground-truth (there is nothing new to store)")
        with run.lock():
            run.write_counts(results)
            try:
                info = run.read_info() if run.is_run() else None
            except FruitappError:  # a damaged run.json: the counts still go out, as write_counts does
                info = None
            if info is not None:  # run.json is what a recount scores against: else the next one undoes --write
                run.write_info(dataclasses.replace(info, ground_truth={
                    r.tree: r.ground_truth for r in results if r.ground_truth is not None}))
    return 0


def _tracking_metrics(run) -> dict[str, dict]:
    """MOTA / IDF1 / HOTA of the counted tracks per tree (a row's over the whole row), where the
    dataset has gt/mot_gt.txt."""
    if not run.is_run():
        return {}
    loaded = LoadedRun(run.path, skip_incomplete=True)
    out = {}
    for tree, outputs in loaded.units.items():
        truth = loaded.dataset / tree / "gt" / "mot_gt.txt"
        if truth.is_file():
            tracks = fruit_tracks(outputs).tracks
            out[tree] = tracking_metrics(read_mot(truth), tracks_to_rows(tracks, loaded.config.correct.min_age(tracks)))
    return out


def cmd_export_tracks(args: argparse.Namespace) -> int:
    """MOTChallenge files and annotated frames (or a WebM video) of a run's cached tracks."""
    loaded = LoadedRun(args.run, skip_incomplete=True)
    trees = args.tree or loaded.trees
    config = loaded.config
    dataset = open_dataset(loaded.info.dataset) if args.frames or args.video else None
    out = Path(args.out)
    for tree in trees:
        if tree not in loaded.outputs:
            raise FruitappError(f"{loaded.run.path}: tree {tree!r} is not fully counted in this run; "
                                "run `fruitapp count` on it first")
        tracks = fruit_tracks(loaded.outputs[tree]).tracks
        min_age = args.track_age or config.correct.min_age(tracks)
        write_mot(out / tree / "mot.txt", tracks)
        write_mot(out / tree / "mot_counted.txt", tracks, min_age=min_age)
        if dataset is not None:
            source = dataset.sequence(tree).open(step=config.input.frame_step)
            images = (frame.image for frame in source)
            target = out / tree / ("tracks.webm" if args.video else "frames")
            export_annotated(images, tracks, min_age, target, video=args.video)
        if not args.quiet:
            print(f"{tree}: {len(tracks.tracks)} tracks, {len(tracks.counted(min_age))} counted (age >= {min_age}) "
                  f"-> {out / tree}")
    return 0


def add_parsers(sub, common) -> None:
    p = sub.add_parser("evaluate", parents=[common], help="score a run's counts against ground truth",
                       description="Print the paper's table for RUN/counts.csv (count / ground truth, L1, error mean "
                                   "and std, before and after correction) against the run's ground truth or "
                                   "--ground-truth CSV.")
    p.add_argument("run", type=Path, metavar="RUN")
    p.add_argument("--ground-truth", type=Path, metavar="CSV", help="a tree,count CSV to score against instead")
    p.add_argument("--write", action="store_true", help="with --ground-truth: store it in counts.csv and summary.json")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--json", action="store_true", help="print the summary (and tracking metrics) as JSON")
    group.add_argument("--markdown", action="store_true",
                       help="print the paper's table, per tree, and tracking metrics (MOTA, IDF1, HOTA) where the "
                            "dataset has truth boxes (gt/mot_gt.txt, as `fruitapp synth` writes)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("export-tracks", parents=[common], help="write a run's tracks as MOTChallenge files and annotated frames",
                       description="For each tree of RUN: OUT/TREE/mot.txt (every track), mot_counted.txt (the counted "
                                   "ones) and, with --frames or --video, the frames with boxes coloured by state "
                                   "(blue new, cyan tracked, green counted) and trajectories.")
    p.add_argument("run", type=Path, metavar="RUN")
    p.add_argument("--out", required=True, type=Path, metavar="DIR")
    p.add_argument("--tree", action="append", metavar="NAME", help="only this tree (repeatable)")
    p.add_argument("--track-age", type=int, metavar="N", help="counting threshold to draw (default: the run's)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--frames", action="store_true", help="write annotated JPEG frames to OUT/TREE/frames/")
    group.add_argument("--video", action="store_true", help="write an annotated OUT/TREE/tracks.webm (VP8: plays in every browser)")
    p.set_defaults(func=cmd_export_tracks)
