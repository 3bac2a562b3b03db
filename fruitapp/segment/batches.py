"""What one training step sees: a random crop of a labelled sample, augmented (scale, rotation,
flips, colour, motion blur, JPEG re-encoding), with its fruit's centres and radii moved alike, and
the loss it is scored by (weighted cross-entropy and soft Dice, with a teacher's soft targets when
distilling; the centre heads' own loss is ``centres.centre_loss``)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from .samples import Sample
from .trainconfig import TrainConfig


def augment(sample: Sample, config: TrainConfig, rng: np.random.Generator,
            fruit_pixels: np.ndarray | None = None,
            soft: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """One random crop ``(crop, crop, 3)`` RGB, its ``(crop, crop)`` mask, ``soft`` (a teacher's
    ``(H, W)`` uint8 fruit probability of the sample, 0-255) cropped alike or None, and the labelled
    fruit as ``(k, 3)`` ``[x, y, radius]`` in the crop's pixels (the centre heads' targets: each box's
    centre, and half its mean side). ``fruit_pixels`` (the flat indices of the mask's fruit pixels,
    computed once per sample) keeps a step's cost independent of the image size."""
    height, width = sample.mask.shape
    scale = math.exp(rng.uniform(math.log(config.scale_min), math.log(config.scale_max)))
    angle = rng.uniform(-config.rotation_deg, config.rotation_deg)
    # Crop centres favour fruit half of the time, so a crop is rarely all leaves.
    if fruit_pixels is None:
        fruit_pixels = np.flatnonzero(sample.mask)
    if rng.random() < 0.5 and len(fruit_pixels):
        y, x = divmod(int(fruit_pixels[rng.integers(len(fruit_pixels))]), width)
        cx, cy = x + rng.normal(0, 20), y + rng.normal(0, 20)
    else:
        cx, cy = rng.uniform(0, width), rng.uniform(0, height)
    half = config.crop / 2
    matrix = cv2.getRotationMatrix2D((float(cx), float(cy)), angle, scale)
    matrix[:, 2] += (half - cx, half - cy)
    if rng.random() < 0.5:  # horizontal flip
        matrix[0] = -matrix[0]
        matrix[0, 2] += config.crop
    if rng.random() < 0.2:  # vertical flip
        matrix[1] = -matrix[1]
        matrix[1, 2] += config.crop
    size = (config.crop, config.crop)
    fruit = _crop_fruit(sample.boxes, matrix, scale, width, height, config.crop)
    image = cv2.warpAffine(sample.image, matrix, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    mask = cv2.warpAffine(sample.mask, matrix, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT_101)
    if soft is not None:
        soft = cv2.warpAffine(soft, matrix, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-config.hue_shift, config.hue_shift)) % 180
    hsv[..., 1] *= rng.uniform(1 - config.saturation, 1 + config.saturation)
    hsv[..., 2] *= rng.uniform(1 - config.brightness, 1 + config.brightness)
    image = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB)
    if rng.random() < config.blur_probability:
        k = int(rng.choice([3, 5]))
        kernel = np.zeros((k, k), np.float32)
        kernel[k // 2] = 1.0 / k  # motion blur along the walking direction
        image = cv2.filter2D(image, -1, kernel)
    if config.jpeg_probability > 0 and rng.random() < config.jpeg_probability:  # no draw when off: as before
        quality = int(rng.integers(30, 91))
        encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1]
        image = cv2.imdecode(encoded, cv2.IMREAD_UNCHANGED)
    return image, mask, soft, fruit


def _crop_fruit(boxes: np.ndarray, matrix: np.ndarray, scale: float, width: int, height: int,
                crop: int) -> np.ndarray:
    """The labelled fruit as ``(k, 3)`` ``[x, y, radius]`` in a crop warped by ``matrix``: each box's
    centre and half its mean side, and their mirror images across the image's edges, which the warp's
    reflected border shows as fruit too (a head taught that a mirrored fruit is none would learn to
    doubt fruit near an edge). Only those that reach the crop are kept."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    x, y = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    radius = ((boxes[:, 2] - boxes[:, 0]) + (boxes[:, 3] - boxes[:, 1])) / 4 * scale
    # BORDER_REFLECT_101 mirrors about the first and last pixel centres
    mirrored_x = (x, 1 - x, 2 * width - 1 - x)
    mirrored_y = (y, 1 - y, 2 * height - 1 - y)
    copies = [np.stack([mx, my, np.ones(len(x))], axis=1) for mx in mirrored_x for my in mirrored_y]
    points = np.concatenate(copies) @ matrix.T
    radii = np.tile(radius, 9)
    reach = (points > -radii[:, None]).all(axis=1) & (points < crop + radii[:, None]).all(axis=1)
    return np.column_stack([points, radii])[reach]


def segmentation_loss(logits: torch.Tensor, target: torch.Tensor, config: TrainConfig,
                      soft: torch.Tensor | None = None) -> torch.Tensor:
    """Weighted cross-entropy + soft Dice of the fruit class; with ``soft`` (a teacher's ``(B, H, W)``
    fruit probability), + ``distill_weight`` x the cross-entropy against it, fruit weighted as the labels."""
    weight = torch.tensor([1.0, config.fruit_weight], device=logits.device)
    ce = F.cross_entropy(logits, target, weight=weight)
    prob = logits.softmax(dim=1)[:, 1]
    fruit = (target == 1).float()
    dice = 1 - (2 * (prob * fruit).sum() + 1) / (prob.sum() + fruit.sum() + 1)
    loss = ce + config.dice_weight * dice
    if soft is not None:
        log_p = logits.log_softmax(dim=1)
        per_pixel = -(config.fruit_weight * soft * log_p[:, 1] + (1 - soft) * log_p[:, 0])
        # normalised as F.cross_entropy's weighted mean, so that both terms weigh alike
        loss = loss + config.distill_weight * per_pixel.sum() / (config.fruit_weight * soft + (1 - soft)).sum()
    return loss
