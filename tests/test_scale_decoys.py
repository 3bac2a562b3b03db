"""The automatic inference scale on rendered sequences whose start would mislead it (issue #23).

One rendered day tree, four ways: as rendered, with a large fruit-coloured tag over its first frames,
with its first frames all sky, and with its first frames showing a thin strip of canopy only. Each
must run at about the scale of the undisturbed sequence and count within 10% of it (the tag), or of
the same frames at its scale (sky and grass took fruit away): the start sways the choice of scale
no more than a fixed scale would.
"""

from __future__ import annotations

import csv
import dataclasses
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from fruitapp.config import PipelineConfig
from fruitapp.pipeline import count_dataset
from fruitapp.stages import detection_summary

START = 6
"""Frames at the start of the sequence that are disturbed."""
NO_SFM = dataclasses.replace(PipelineConfig(), sfm=dataclasses.replace(PipelineConfig().sfm, enabled=False))


def _tag(index: int, image: np.ndarray) -> np.ndarray:
    """A red plastic tag a quarter of the frame across (a label held up to the camera), drifting with it."""
    from fruitapp.synth.scene import tag_texture

    height, width = image.shape[:2]
    tag = cv2.resize(tag_texture(np.random.default_rng(0))[..., :3], (width // 4, height // 3))
    x, y = width // 2 - index * width // 40, height // 3
    image[y:y + tag.shape[0], x:x + tag.shape[1]] = tag
    return image


def _sky(index: int, image: np.ndarray) -> np.ndarray:
    """The camera tilted up: pale blue sky and sensor noise, nothing else."""
    sky = np.array([215, 175, 130], np.float32)
    return np.clip(sky + np.random.default_rng(index).normal(0, 3, image.shape), 0, 255).astype(np.uint8)


def _sparse(index: int, image: np.ndarray) -> np.ndarray:
    """Only the frame's right edge shows the canopy (the camera still in the gap before the tree)."""
    cut = int(image.shape[1] * 0.85)
    grass = np.array([60, 110, 80], np.float32)
    noise = np.random.default_rng(index).normal(0, 6, (image.shape[0], cut, 3))
    image[:, :cut] = np.clip(grass + noise, 0, 255).astype(np.uint8)
    return image


def _with_start(source: Path, out: Path, edit) -> None:
    shutil.copytree(source, out, ignore=shutil.ignore_patterns("gt"))
    for index, path in enumerate(sorted((out / "frames").iterdir())[:START]):
        cv2.imwrite(str(path), edit(index, cv2.imread(str(path))))


def _counts(run: Path) -> dict[str, int]:
    with open(run / "counts.csv", newline="") as f:
        return {row["tree"]: int(row["uncorrected"]) for row in csv.DictReader(f)}


@pytest.fixture(scope="module")
def disturbed(tmp_path_factory) -> tuple[Path, Path]:
    """The four sequences as one dataset, counted (without SfM: the tracker's count follows the scale)."""
    from fruitapp.synth import preset, render_dataset

    tmp = tmp_path_factory.mktemp("decoys")
    render_dataset(tmp / "rendered", preset("day", width=480, height=360), trees=1, frames=30, seed=7)
    dataset = tmp / "dataset"
    dataset.mkdir()
    _with_start(tmp / "rendered" / "tree_01", dataset / "clean", lambda index, image: image)
    _with_start(tmp / "rendered" / "tree_01", dataset / "tag", _tag)
    _with_start(tmp / "rendered" / "tree_01", dataset / "sky", _sky)
    _with_start(tmp / "rendered" / "tree_01", dataset / "sparse", _sparse)
    count_dataset(dataset, tmp / "auto", NO_SFM)
    return dataset, tmp / "auto"


@pytest.mark.parametrize("start", ["tag", "sky", "sparse"])
def test_a_misleading_start_does_not_move_the_scale_or_the_count(disturbed, start, tmp_path):
    dataset, auto = disturbed
    clean_scale = detection_summary(auto / "trees" / "clean" / "detections.npz").inference_scale
    scale = detection_summary(auto / "trees" / start / "detections.npz").inference_scale
    assert scale == pytest.approx(clean_scale, rel=0.08), (start, scale, clean_scale)
    if start == "tag":
        # the tag only covers part of six frames: the count is the undisturbed sequence's (counted at a
        # fixed scale instead, the tag's own texture breaks into fruit-sized blobs that vary with it)
        expected = _counts(auto)["clean"]
    else:
        # sky and grass took fruit away: the same frames at the undisturbed scale (fixed, no search)
        side = int(round(480 * clean_scale))
        fixed = dataclasses.replace(NO_SFM, segment=dataclasses.replace(NO_SFM.segment, fruit_radius_px=0,
                                                                        min_side=side, max_side=side))
        count_dataset(dataset, tmp_path / "fixed", fixed, trees=[start])
        expected = _counts(tmp_path / "fixed")[start]
    assert _counts(auto)[start] == pytest.approx(expected, rel=0.10), (start, _counts(auto), expected)
