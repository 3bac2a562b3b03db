"""A trained model's card as Markdown (``MODEL.pt.card.md`` beside the weights): what it was trained
from and on, how it finds fruit, its validation scores and settings."""

from __future__ import annotations

from typing import Any

TILE_FRAME_SCALE = 0.45
"""The shared tiles shrunk to the fruit size of a 1280x960 frame."""


def model_card_markdown(card: dict[str, Any]) -> str:
    lines = ["# Model card: fruitapp fruit segmentation", "",
             f"- Architecture: {card['architecture']}",
             f"- Trained from: {card['trained_from']}",
             *([f"- Base weights: {card['base_weights']}"] if card.get("base_weights") else []),
             *([f"- Distilled from: {card['teacher']} (its fruit probability maps of the training images as soft "
                f"targets beside the labels, weight {card['settings']['distill_weight']})"] if card.get("teacher") else []),
             f"- Data: {card.get('data') or 'see train groups below'}",
             f"- Training images: {card['train_images']} from groups {', '.join(card['train_groups'])}",
             f"- Validation images: {card['validation_images']} from groups "
             f"{', '.join(card['validation_groups']) or '(none)'} (split by tree, never by tile)",
             f"- Best epoch: {card['best_epoch']} of {card['epochs_run']} run; training time {card['seconds']} s"
             + (f" on the {card['trained_on']}" if card.get("trained_on") else ""),
             *([f"- Final model: trained again on all {card['refit']['images']} images (the validation ones "
                f"included) for the {card['refit']['epochs']} epochs chosen on validation; the validation scores "
                "below are of the run that chose them"] if card.get("refit") else []),
             f"- Probability threshold: {card.get('threshold', 0.5)} (best mean validation F1; used when the "
             "config's segment.threshold is null)",
             *([f"- Fruit found by: the centre map's peaks above {card['centre_threshold']} (centre and radius "
                "heads; segment.fruit_by) and the blobs no peak's circle covers (segment.centre_blobs); the mask kept for "
                "the fruit-focused SfM"] if card.get("centre_threshold")
               else []),
             f"- Fruit radius for the automatic scale: {card.get('fruit_radius_px', 'none (14 px used)')} px "
             "(best validation F1 at the automatic scale; used when segment.fruit_radius_px is null)",
             *([f"- Fruit radius for a sequence's automatic scale: {card['sequence_fruit_radius_px']} px, chosen "
                f"{card.get('sequence_fruit_radius_chosen', 'on counts')}"] if card.get("sequence_fruit_radius_px") else []),
             ""]
    if "validation" in card:
        lines += ["## Validation (a detection's centre inside a labelled box, each box once)", "",
                  "| image scale | precision | recall | F1 |", "| --- | ---: | ---: | ---: |"]
        for scale, m in card["validation"].items():
            lines.append(f"| {scale} | {m['precision']:.3f} | {m['recall']:.3f} | {m['f1']:.3f} |")
        scales = ("1.0 is the labelled images as they are; "
                  + (f"{TILE_FRAME_SCALE} is the fruit size of a 1280x960 orchard frame; "
                     if str(TILE_FRAME_SCALE) in card["validation"] else ""))
        lines += ["", f"Scale {scales}auto is the automatic scale "
                      "(`fruitapp detect` on a folder of these images); only fruit on the photographed tree "
                      "is labelled, so detections of fruit on the row behind count as false positives here.", ""]
    lines += ["## Settings", "", "```", *(f"{k} = {v}" for k, v in card["settings"].items()), "```", ""]
    return "\n".join(lines)
