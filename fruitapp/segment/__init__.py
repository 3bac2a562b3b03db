"""Fruit detection: the networks (model, lite) and their inference (network, infer), a frame's fruit as
the centre map's peaks (centres: also the heads' targets and loss) or as blobs of the probability map
(blobs), the fruit size the automatic scale aims at (fruitsize), label import (labels), labelled samples
(samples), training and its settings (batches: augmented crops and the loss; train, trainconfig,
teacher, checkpoint, modelcard), validation (validate) and `fruitapp detect` (detect).

Modules: model, lite, network, infer, centres, blobs, fruitsize, labels, samples, batches, train, trainconfig, teacher, checkpoint, modelcard, validate, detect.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "blobs": ("blobs_from_probability",),
    "centres": ("centre_targets", "fruit_from_centres"),
    "detect": ("detect_images",),
    "fruitsize": ("image_fruit_radius", "upper_quartile_radius"),
    "infer": ("NAMED_MODELS", "SEQUENCE_FRUIT_RADIUS_PX", "SHIPPED_MODEL", "Segmenter", "load_model", "model_path",
        "save_model", "spread_sample"),
    "labels": ("FruitLabels", "LabelledImage", "load_labelled_images", "read_svg_circles"),
    "model": ("FCN8s", "parameter_count", "with_centre_heads"),
    "modelcard": ("model_card_markdown",),
    "network": ("Network", "int8_engine", "resolve_device", "resolve_precision"),
    "samples": ("LABEL_NAME", "at_fruit_radius", "group_of", "load_samples", "scaled_bgr", "split_by_group"),
    "train": ("TrainConfig", "base_f1", "seconds_at_most", "train", "train_to_file", "validation_scales"),
    "trainconfig": ("ENCODERS", "TrainConfig"),
    "validate": ("evaluate_samples",),
})
