"""What one training step sees: a random crop of a labelled sample, augmented (scale, rotation,
flips, colour, motion blur, JPEG re-encoding), and the loss it is scored by (weighted cross-entropy
and soft Dice, with a teacher's soft targets when distilling)."""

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
            soft: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One random crop ``(crop, crop, 3)`` RGB, its ``(crop, crop)`` mask, and ``soft`` (a teacher's
    ``(H, W)`` uint8 fruit probability of the sample, 0-255) cropped alike, or None. ``fruit_pixels``
    (the flat indices of the mask's fruit pixels, computed once per sample) keeps a step's cost
    independent of the image size."""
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
    return image, mask, soft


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
