"""Small fixtures: tiny datasets written with OpenCV into tmp_path (no bundled data needed)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

CAMERA = {"model": "PINHOLE", "width": 64, "height": 48, "fx": 70.0, "fy": 70.0, "cx": 32.0, "cy": 24.0}


def frame_image(index: int, width: int = 64, height: int = 48) -> np.ndarray:
    """A frame whose content encodes its index: a red disc moving right by 3 px per frame."""
    image = np.full((height, width, 3), 40, np.uint8)
    cv2.circle(image, (8 + 3 * index, height // 2), 5, (0, 0, 220), -1)
    cv2.putText(image, str(index), (2, 10), cv2.FONT_HERSHEY_PLAIN, 0.7, (255, 255, 255), 1)
    return image


def write_sequence(folder: Path, frames: int = 5, camera: dict | None = CAMERA, names: list[str] | None = None) -> Path:
    (folder / "frames").mkdir(parents=True, exist_ok=True)
    names = names or [f"{i:04d}.png" for i in range(frames)]
    for i, name in enumerate(names):
        cv2.imwrite(str(folder / "frames" / name), frame_image(i))
    if camera is not None:
        (folder / "camera.json").write_text(json.dumps(camera))
    return folder


def write_video(path: Path, frames: int = 10) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for i in range(frames):
        writer.write(frame_image(i))
    writer.release()
    return path


def write_dataset(root: Path, trees: dict[str, int] | None = None, truth: dict[str, int] | None = None) -> Path:
    trees = trees or {"tree1": 4, "tree2": 3}
    for name, frames in trees.items():
        write_sequence(root / name, frames)
    if truth is not None:
        lines = ["tree,count"] + [f"{k},{v}" for k, v in truth.items()]
        (root / "ground_truth.csv").write_text("\n".join(lines) + "\n")
    return root


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    return write_dataset(tmp_path / "orchard", truth={"tree1": 3, "tree2": 2})


REPO = Path(__file__).resolve().parents[1]
SAMPLE_TILES = REPO / "data_samples" / "tiles"


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory) -> Path:
    """An untrained (random) but valid fruitapp model file: for plumbing, not accuracy."""
    import torch

    from fruitapp.segment.infer import save_model
    from fruitapp.segment.model import FCN8s

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("models") / "tiny.pt"
    save_model(path, FCN8s(width=0.125), {"note": "random weights for tests"})
    return path


@pytest.fixture(scope="session")
def rendered_orchard(tmp_path_factory) -> Path:
    """Two small rendered day trees (400x300, 16 frames) with exact truth: enough for SfM and the correction."""
    from fruitapp.synth import preset, render_dataset

    root = tmp_path_factory.mktemp("rendered") / "orchard"
    render_dataset(root, preset("day", width=400, height=300), trees=2, frames=16, seed=4)
    return root


@pytest.fixture(scope="session")
def counted_orchard(rendered_orchard, tmp_path_factory) -> Path:
    """``rendered_orchard`` counted once with the shipped model (a finished run folder, read-only for tests)."""
    from fruitapp.run.pipeline import count_dataset

    run = tmp_path_factory.mktemp("counted") / "run"
    count_dataset(rendered_orchard, run)
    return run


@pytest.fixture(scope="session")
def rendered_row(tmp_path_factory) -> Path:
    """One rendered day row past 3 trees (480x360, 12 frames per tree's width: 30 frames), with trees.csv."""
    from fruitapp.synth import preset, render_row_dataset

    root = tmp_path_factory.mktemp("row") / "one row"
    render_row_dataset(root, preset("day", width=480, height=360), trees=3, frames=12, seed=5)
    return root


@pytest.fixture(scope="session")
def counted_row(rendered_row, tmp_path_factory) -> Path:
    """``rendered_row`` counted once, its SfM in chunks of 16 frames (so that they are merged); read-only."""
    import dataclasses

    from fruitapp.core.config import PipelineConfig
    from fruitapp.run.pipeline import count_dataset

    config = PipelineConfig()
    config = dataclasses.replace(config, sfm=dataclasses.replace(config.sfm, chunk_frames=16, chunk_overlap=6))
    run = tmp_path_factory.mktemp("row-run") / "run"
    count_dataset(rendered_row, run, config)
    return run
