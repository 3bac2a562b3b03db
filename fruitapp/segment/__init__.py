"""Fruit segmentation: the networks (model, lite) and their inference (network, infer), probability
map -> blobs (blobs), label import (labels), labelled samples (samples), training and its settings
(batches: augmented crops and the loss; train, trainconfig, teacher, checkpoint), validation (validate) and
`fruitapp detect` (detect).

Modules: model, lite, network, infer, blobs, labels, samples, batches, train, trainconfig, teacher, checkpoint, validate, detect.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "blobs": ("blobs_from_probability",),
    "detect": ("detect_images",),
    "infer": ("NAMED_MODELS", "SEQUENCE_FRUIT_RADIUS_PX", "SHIPPED_MODEL", "Segmenter", "image_fruit_radius",
        "load_model", "model_path", "save_model", "spread_sample"),
    "labels": ("FruitLabels", "LabelledImage", "load_labelled_images", "read_svg_circles"),
    "model": ("FCN8s", "parameter_count"),
    "network": ("Network", "int8_engine", "resolve_precision"),
    "samples": ("LABEL_NAME", "at_fruit_radius", "group_of", "load_samples", "scaled_bgr", "split_by_group"),
    "train": ("TrainConfig", "base_f1", "model_card_markdown", "seconds_at_most", "train", "train_to_file",
        "validation_scales"),
    "trainconfig": ("ENCODERS", "TrainConfig"),
    "validate": ("evaluate_samples",),
})
