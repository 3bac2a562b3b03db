"""Train the shipped apple model on ../shared/data/applebbch81 (red) and applebbch76 (green) and
score it on held-out trees of each.

Trees (tree codes in the file names) are split three ways with a fixed seed: test trees are never
seen in training, in either set (``bench.common.apple_sets_split``); the rest are split again by
``train()`` into training and validation trees (early stopping, threshold). The held-out F1 printed
here is the number to quote. A run stopped part-way goes on with ``--resume``.

    python -m bench train_apple_model [--sets red green] [--encoder efficientnet-lite0] [--resume]
        [--half] [--out fruitapp/segment/weights/apple_fcn8s.pt] [--base MODEL] [--teacher accurate]

``--teacher``: a distilled student, the teacher's fruit maps of the training tiles as soft targets
beside the labels (``TrainConfig.teacher``); ``--base``: start from that model's weights.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import logging
from pathlib import Path

from bench.common import APPLES, FAST_MODEL, GREEN_APPLES, apple_sets_split, stopwatch
from fruitapp.core.config import SegmentConfig
from fruitapp.segment.infer import load_model, save_model
from fruitapp.segment.samples import group_of, load_samples
from fruitapp.segment.train import TrainConfig, train_to_file
from fruitapp.segment.trainconfig import ENCODERS
from fruitapp.segment.validate import evaluate_samples

ATTRIBUTION = {
    "red": "AppleBBCH81 (LatHort orchard, Dobele, Latvia; CC BY 4.0), Kaggle set projectlzp201910094/applebbch81, "
           "commit 982445d15077531a3bff0da27aa1764c64863fca",
    "green": "AppleBBCH76 (LatHort orchard, Dobele, Latvia; CC BY 4.0), commit b3d65559b8aaf54156d1cc65727ed25c429859d9",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--encoder", choices=list(ENCODERS), default=TrainConfig.encoder)
    parser.add_argument("--learning-rate", type=float, default=TrainConfig.learning_rate)
    parser.add_argument("--width", type=float, default=0.125)
    parser.add_argument("--stem", choices=["vgg", "strided"], default=TrainConfig.stem)
    parser.add_argument("--steps-per-epoch", type=int, default=TrainConfig.steps_per_epoch)
    parser.add_argument("--epochs", type=int, default=TrainConfig.epochs)
    parser.add_argument("--out", type=Path, default=FAST_MODEL)
    parser.add_argument("--scale-min", type=float, default=TrainConfig.scale_min)
    parser.add_argument("--scale-max", type=float, default=TrainConfig.scale_max)
    parser.add_argument("--eval-scales", type=float, nargs="+", default=list(TrainConfig.eval_scales),
                        help="validation scales (early stopping and the threshold)")
    parser.add_argument("--sets", nargs="+", choices=list(ATTRIBUTION), default=list(ATTRIBUTION),
                        help="apple sets to train on (the test trees of both are scored either way)")
    parser.add_argument("--patience", type=int, default=TrainConfig.patience)
    parser.add_argument("--base", type=Path, help="start from this model's weights (its architecture kept)")
    parser.add_argument("--teacher", help="distil this model (path or shipped name): its maps as soft targets")
    parser.add_argument("--distill-weight", type=float, default=TrainConfig.distill_weight)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--resume", action="store_true", help="go on from OUT.checkpoint (an interrupted run)")
    parser.add_argument("--score-only", action="store_true", help="only score OUT on the test trees (no training)")
    parser.add_argument("--lr-base", type=float, help="with --base: the learning rate (default --learning-rate)")
    parser.add_argument("--half", action="store_true",
                        help="store the trained weights as float16 (half the file, as the shipped ones), then score that")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    all_train, tests, test_trees = apple_sets_split(args.seed)
    folders = {"red": APPLES.name, "green": GREEN_APPLES.name}
    train_items = [i for i in all_train if any(folders[s] in i.image_path.parts for s in args.sets)]
    trees = {group_of(i.image_path) for i in train_items}
    config = dataclasses.replace(TrainConfig(), encoder=args.encoder, learning_rate=args.lr_base or args.learning_rate,
                                 width=args.width,
                                 stem=args.stem, epochs=args.epochs, patience=args.patience,
                                 steps_per_epoch=args.steps_per_epoch, seed=args.seed, threads=args.threads,
                                 scale_min=args.scale_min, scale_max=args.scale_max,
                                 eval_scales=tuple(args.eval_scales), teacher=args.teacher,
                                 distill_weight=args.distill_weight)
    data_note = (f"{'; '.join(ATTRIBUTION[s] for s in args.sets)}; {len(train_items)} tiles of {len(trees)} trees "
                 f"(test trees held out of every set: {', '.join(sorted(test_trees))})")
    with stopwatch() as watch:
        if not args.score_only:
            train_to_file(train_items, args.out, config, base_model=args.base, data_note=data_note, resume=args.resume,
                          progress=lambda e, n, row: print(f"epoch {e}/{n}: {row}", flush=True))
    seconds = watch.seconds
    if args.half and not args.score_only:
        trained = load_model(args.out)
        save_model(args.out, trained.model, trained.card, half=True)
    loaded = load_model(args.out)
    model, threshold = loaded.model, float(loaded.card.get("threshold", 0.5))
    ways = ("centres", "blobs") if model.centres else ("blobs",)
    print(f"\n{datetime.date.today()} {loaded.card.get('architecture')}, {args.stem} stem, {len(train_items)} training tiles "
          f"({' + '.join(args.sets)}), {len(test_trees)} held-out trees, {seconds / 60:.1f} min training "
          f"(this run), threshold {threshold} (calibrated on validation trees)")
    report = {"trees": sorted(test_trees)}
    for kind, items in tests.items():
        test = load_samples(items)
        print(f"\n{kind} apples, {len(items)} test tiles\n| fruit by | test scale | precision | recall | F1 |\n"
              "| --- | --- | ---: | ---: | ---: |")
        results: dict = {}
        for way in ways:
            for scale in (1.0, 0.7, 0.55, 0.45, None):
                m = evaluate_samples(model, test, scale, SegmentConfig(fruit_by=way), threshold=threshold,
                                     fruit_radius=loaded.card.get("fruit_radius_px"),
                                     centre_threshold=loaded.card.get("centre_threshold"))
                key = str(scale or "auto")
                results[key if way == ways[0] else f"{way}@{key}"] = m.to_dict()
                print(f"| {way} | {scale or 'automatic (as fruitapp detect)'} | {m.precision:.3f} | {m.recall:.3f} | "
                      f"{m.f1:.3f} |")
        report[kind] = {"tiles": len(items), "fruit_by": ways[0], "metrics": results}
    Path(str(args.out) + ".test.json").write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
