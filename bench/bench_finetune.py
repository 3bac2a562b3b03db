"""Fine-tuning benchmark: the shipped apple model adapted to pears (or green apples) with 10 and 30
labelled tiles, scored on trees held out of fine-tuning; and the time to fine-tune on 10 frames of
1280x960. Each fine-tune runs with the defaults (the best epoch on held-back trees) and, with
``--compare-refit``, also with ``refit`` (the final model trained again on every tile for the
epochs chosen, kept where it scores at least as well on the held-back tiles).

    python -m bench finetune [--base fruitapp/segment/weights/apple_fcn8s.pt] [--fruit pear|green]
        [--compare-refit] [--frames-only] [--set NAME=VALUE ...]

``--set`` changes a fine-tuning setting (``TrainConfig``) from ``TrainConfig.fine_tune``'s defaults.

Green apples: the test tiles are the shipped models' green test trees (``bench.common.apple_sets_split``),
the labelled tiles are drawn from the other green trees.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import cv2
import numpy as np

from bench.common import GREEN_APPLES, apple_sets_split, changed, pear_items, stopwatch
from fruitapp.segment.infer import SHIPPED_MODEL, load_model
from fruitapp.segment.labels import FruitLabels, LabelledImage
from fruitapp.segment.samples import group_of, load_samples
from fruitapp.segment.train import TrainConfig, train_to_file, validation_scales
from fruitapp.segment.validate import evaluate_samples

TEST_TREES = 3


def frame_items(items, folder: Path, count: int = 10) -> list[LabelledImage]:
    """``count`` 1280x960 frames, each 2 x 2 pear tiles at the fruit size of an orchard frame."""
    frames = []
    for k in range(count):
        frame = np.zeros((960, 1280, 3), np.uint8)
        boxes = []
        for j, item in enumerate(items[4 * k:4 * k + 4]):
            image = cv2.imread(str(item.image_path))
            r, c = divmod(j, 2)
            frame[r * 480:(r + 1) * 480, c * 640:(c + 1) * 640] = cv2.resize(image, (640, 480))
            b = item.labels.boxes * [1, 0.75, 1, 0.75] + [c * 640, r * 480, c * 640, r * 480]
            boxes.append(b)
        path = folder / f"frame_{k:02d}.jpg"
        cv2.imwrite(str(path), frame)
        b = np.concatenate(boxes)
        ellipses = np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2, (b[:, 2] - b[:, 0]) / 2,
                             (b[:, 3] - b[:, 1]) / 2], 1)
        frames.append(LabelledImage(path, FruitLabels(width=1280, height=960, boxes=b, ellipses=ellipses)))
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, default=SHIPPED_MODEL)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fruit", choices=["pear", "green"], default="pear")
    parser.add_argument("--compare-refit", action="store_true",
                        help="also fine-tune with the final model trained again on every tile (refit)")
    parser.add_argument("--frames-only", action="store_true", help="only time the fine-tune on 10 frames")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a fine-tuning setting changed (TrainConfig), e.g. steps_per_epoch=15")
    args = parser.parse_args()
    args.config = changed(TrainConfig.fine_tune(seed=args.seed), args.set)
    if args.set:
        print(f"Fine-tuning settings changed: {', '.join(args.set)}\n")
    rng = np.random.default_rng(args.seed)
    if args.fruit == "pear":
        items = pear_items()
        trees = sorted({group_of(i.image_path) for i in items})
        held = set(rng.choice(trees, TEST_TREES, replace=False).tolist())
        pool = [i for i in items if group_of(i.image_path) not in held]
        test = load_samples([i for i in items if group_of(i.image_path) in held])
    else:
        train_items, tests, _ = apple_sets_split()
        pool = [i for i in train_items if GREEN_APPLES.name in i.image_path.parts]
        test = load_samples(tests["green"])
        held = {s.group for s in test}
    print(f"Base {args.base.name}; {args.fruit} test: {len(test)} tiles of {len(held)} held-out trees "
          f"{', '.join(sorted(held))}\n")
    print("| training | tiles | minutes | test P | test R | test F1 (tile scale) | test F1 (frame scale 0.45) "
          "| test P, R, F1 (automatic scale, as fruitapp detect) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    def scores(path: Path):
        loaded = load_model(path)
        threshold, centre = float(loaded.card.get("threshold", 0.5)), loaded.card.get("centre_threshold")
        return (evaluate_samples(loaded.model, test, 1.0, threshold=threshold, centre_threshold=centre),
                evaluate_samples(loaded.model, test, 0.45, threshold=threshold, centre_threshold=centre),
                evaluate_samples(loaded.model, test, None, threshold=threshold, centre_threshold=centre,
                                 fruit_radius=loaded.card.get("fruit_radius_px")))

    def auto(m) -> str:
        return f"{m.precision:.3f}, {m.recall:.3f}, **{m.f1:.3f}**"

    if args.frames_only:
        with tempfile.TemporaryDirectory() as tmp:
            time_frames(pool, Path(tmp), args)
        return
    m1, m2, m3 = scores(args.base)
    print(f"| apple model as shipped | 0 | 0 | {m1.precision:.3f} | {m1.recall:.3f} | {m1.f1:.3f} | {m2.f1:.3f} | "
          f"{auto(m3)} |", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        variants = [(f"fine-tuned ({', '.join(args.set) or 'defaults'})", args.config)]
        if args.compare_refit:
            variants.append(("with the refit", dataclasses.replace(args.config, refit=True)))
        for count in (10, 30):
            chosen = [pool[i] for i in sorted(rng.choice(len(pool), count, replace=False))]
            for label, config in variants:
                out = Path(tmp) / f"{args.fruit}{count}.pt"
                with stopwatch() as watch:
                    card = train_to_file(chosen, out, config, base_model=args.base)
                m1, m2, m3 = scores(out)
                epochs = (f"; {card['refit']['epochs']} epochs chosen" if card.get("refit") else
                          "; discarded" if card.get("refit_discarded") else "")
                print(f"| {label}{epochs} | {count} | {watch.seconds / 60:.1f} | {m1.precision:.3f} | {m1.recall:.3f} | "
                      f"{m1.f1:.3f} | {m2.f1:.3f} | {auto(m3)} |", flush=True)
        time_frames(pool, Path(tmp), args)


def time_frames(pool, tmp: Path, args) -> None:
    """Fine-tune on 10 labelled 1280x960 frames as `fruitapp train` does (its validation scales)."""
    frames = frame_items(pool, tmp)
    config = dataclasses.replace(args.config, eval_scales=validation_scales(frames))
    with stopwatch() as watch:
        card = train_to_file(frames, tmp / "frames.pt", config, base_model=args.base)
    final = (f", then {card['refit']['epochs']} epochs on all 10 frames" if card.get("refit") else "")
    print(f"\nFine-tuning with {'the changed settings' if args.set else 'default settings'} on 10 labelled 1280x960 frames: "
          f"{watch.seconds / 60:.1f} minutes (validation scales {config.eval_scales}, "
          f"{card['epochs_run']} epochs of {config.steps_per_epoch} batches{final})")


if __name__ == "__main__":
    main()
