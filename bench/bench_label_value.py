"""What labelling a few frames is worth: rendered orchards of a fruit the shipped model was not trained
on (pears; day and night), counted with the shipped model, then with it fine-tuned on 3, 5 and 10
labelled frames through the Label tab's own path (``tuning.fine_tune_dataset``, default settings).

The labels are what a careful user would draw: the renderer's truth boxes (``gt/mot_gt.txt``) of the
tree in front, seen at least 25%, as circles; the frames are the ones the Label tab suggests (spread
over the trees, the most unsure blobs first), the 3 inside the 5 inside the 10. Reported per model:
the count error against the own truth (``ground_truth.csv``), and detection F1 on the frames nobody
labelled (the count's cached detections against the truth boxes, centre in box, every 2nd frame).
The minutes of each fine-tune are those of the page with nothing else running.

    python -m bench label_value [--trees 3] [--frames 30] [--out /tmp/label_value]
    python -m bench label_value --time-only   # the page's fine-tune on 10 labelled 1280x960 frames, timed
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from bench.common import size, stopwatch, truth_boxes
from fruitapp.adapt.labelstore import choose_model, save_frame_labels, with_dataset_model
from fruitapp.adapt.tuning import LabelSession, fine_tune_dataset
from fruitapp.core.config import PipelineConfig
from fruitapp.inputs.datasets import open_dataset
from fruitapp.metrics.detection import DetectionMetrics, match_detections
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.session import LoadedRun
from fruitapp.synth import preset, render_dataset

VISIBLE = 0.25
LABEL_COUNTS = (3, 5, 10)
SEEDS = {"day": 31, "night": 32}


def count(root: Path, run: Path) -> LoadedRun:
    config, _ = with_dataset_model(PipelineConfig(), root)
    count_dataset(open_dataset(root), run, config)
    return LoadedRun(run)


def scores(loaded: LoadedRun, truth: dict[str, dict[int, np.ndarray]], labelled: set[tuple[str, int]]):
    errors, total = [], DetectionMetrics(0, 0, 0)
    for tree, view in loaded.count().items():
        r = view.result
        errors.append(100.0 * (r.corrected - r.ground_truth) / r.ground_truth)
        frames = loaded.outputs[tree]["detections"].frames
        for i in range(0, len(frames), 2):
            if (tree, i) in labelled:
                continue
            boxes = truth[tree].get(i, np.zeros((0, 4)))
            d = frames[i]
            total = total + match_detections(d.centers, d.boxes, d.scores, boxes)
    e = np.array(errors)
    return float(e.mean()), float(e.std()), float(np.abs(e).mean()), total


def label_from_truth(dataset, session: LabelSession, frames, truth) -> None:
    """Save the truth circles of ``frames`` as the Label tab would."""
    for tree, i in frames:
        image, path = session.frame(tree, i)
        boxes = truth[tree].get(i, np.zeros((0, 4)))
        circles = [[(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, max(1.0, (b[2] - b[0] + b[3] - b[1]) / 4)] for b in boxes]
        save_frame_labels(dataset, tree, i, circles, image, path)


def render(root: Path, name: str, args, width: int, height: int) -> None:
    if not (root / "ground_truth.csv").is_file():
        shutil.rmtree(root, ignore_errors=True)
        render_dataset(root, preset(name, width=width, height=height, fruit_texture="pear"), trees=args.trees,
                       frames=args.frames, seed=SEEDS[name])
    for folder in ("labels", "models"):
        shutil.rmtree(root / folder, ignore_errors=True)


def time_only(args, width: int, height: int) -> None:
    """The Label tab's fine-tune, default settings, on 10 labelled frames (suggested, nothing counted)."""
    root = args.out / "pear_day"
    render(root, "day", args, width, height)
    dataset = open_dataset(root)
    session = LabelSession(dataset)
    truth = {t: truth_boxes(root / t, VISIBLE) for t in dataset.trees}
    label_from_truth(dataset, session, session.suggestions(10), truth)
    said: dict = {}

    def progress(epoch: int, epochs: int, row: dict) -> None:
        if "at_most_seconds" in row:  # what the page says up front, from the first steps measured
            said.update(row, epochs=epochs)
        elif not row.get("final"):
            said["choosing"] = epoch

    with stopwatch() as watch:
        result = fine_tune_dataset(dataset, "fast", choose=False, progress=progress)
    final = (f", then the final model on all {result.train_frames} frames for the {result.final_epochs} epochs "
             "chosen" if result.final_epochs else "")
    print(f"The Label tab's fine-tune with default settings on 10 labelled {width}x{height} frames of "
          f"{len(dataset.trees)} trees: {watch.seconds / 60:.1f} minutes (held-back F1 "
          f"{result.before_f1:.3f} -> {result.after_f1:.3f}, {result.validation_frames} frames of "
          f"{', '.join(result.validation_trees)} held back; {said.get('choosing')} of {said.get('epochs')} epochs "
          f"run to choose{final}). Said up front: at most {said.get('at_most_seconds', 0) / 60:.1f} minutes for "
          f"the {said.get('epochs')} epochs (measured {said.get('step_seconds')} s a step).")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trees", type=int, default=3)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--presets", default="day,night")
    parser.add_argument("--out", type=Path, default=Path("/tmp/label_value"))
    parser.add_argument("--time-only", action="store_true", help="only time the fine-tune on 10 labelled frames")
    args = parser.parse_args()
    width, height = size(args.size)
    if args.time_only:
        time_only(args, width, height)
        return
    print("| orchard (pears) | model | labelled frames | fine-tune min | count error mean % | std % | mean abs % "
          "| F1 unlabelled frames (P, R) |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |", flush=True)
    for name in args.presets.split(","):
        root = args.out / f"pear_{name}"
        render(root, name, args, width, height)
        dataset = open_dataset(root)
        truth = {t: truth_boxes(root / t, VISIBLE) for t in dataset.trees}
        base = count(root, args.out / f"run_{name}_shipped")
        row = scores(base, truth, set())
        print(f"| {name}, {args.trees} trees x {args.frames} frames | shipped apple model | 0 | - | {row[0]:+.1f} | "
              f"{row[1]:.1f} | {row[2]:.1f} | {row[3].f1:.3f} ({row[3].precision:.2f}, {row[3].recall:.2f}) |",
              flush=True)
        session = LabelSession(dataset, base)
        order = session.suggestions(max(LABEL_COUNTS))
        for n in LABEL_COUNTS:
            for folder in ("labels", "models"):
                shutil.rmtree(root / folder, ignore_errors=True)
            label_from_truth(dataset, session, order[:n], truth)
            with stopwatch() as watch:
                result = fine_tune_dataset(dataset, "fast")
            minutes = watch.seconds / 60
            choose_model(root, result.model)  # counted with it even where its held-back F1 fell
            tuned = count(root, args.out / f"run_{name}_{n}")
            row = scores(tuned, truth, set(order[:n]))
            print(f"| {name} | fine-tuned (held-back F1 {result.before_f1 or 0:.2f} -> {result.after_f1 or 0:.2f}) | "
                  f"{n} | {minutes:.1f} | {row[0]:+.1f} | {row[1]:.1f} | {row[2]:.1f} | "
                  f"{row[3].f1:.3f} ({row[3].precision:.2f}, {row[3].recall:.2f}) |", flush=True)


if __name__ == "__main__":
    main()
