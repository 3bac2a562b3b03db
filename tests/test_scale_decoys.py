"""The automatic inference scale on rendered sequences whose start would mislead it.

One rendered day tree, four ways: as rendered, with a large fruit-coloured tag over its first frames,
with its first frames all sky, and with its first frames showing a thin strip of canopy only. Each
must run at about the scale of the undisturbed sequence and count within 10% of it (the tag), or of
the same frames at its scale (sky and grass took fruit away): the start sways the choice of scale
no more than a fixed scale would.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import pytest

from fruitapp.core.config import PipelineConfig
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.stages import detection_summary
from fruitapp.synth.starts import STARTS, copy_with_start

NO_SFM = dataclasses.replace(PipelineConfig(), sfm=dataclasses.replace(PipelineConfig().sfm, enabled=False))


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
    copy_with_start(tmp / "rendered" / "tree_01", dataset / "clean", None)
    for start, edit in STARTS.items():
        copy_with_start(tmp / "rendered" / "tree_01", dataset / start, edit)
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
