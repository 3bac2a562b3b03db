"""The synthetic orchard renderer: its truth agrees with its pixels and geometry, and SfM can use it."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from fruitapp.cli import main
from fruitapp.inputs.datasets import open_dataset, read_camera, read_ground_truth
from fruitapp.synth import preset, read_poses, render_dataset
from fruitapp.synth.dataset import tree_name

SMALL = {"width": 320, "height": 240}


def _fruits(tree: Path) -> list[dict]:
    with open(tree / "gt" / "fruits.csv", newline="") as f:
        return list(csv.DictReader(f))


def _mot(tree: Path) -> np.ndarray:
    return np.loadtxt(tree / "gt" / "mot_gt.txt", delimiter=",", ndmin=2)


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        h.update(str(path.relative_to(folder)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module", params=["day", "night"])
def rendered(request, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp(f"synth_{request.param}")
    render_dataset(out, preset(request.param, **SMALL), trees=1, frames=10, seed=1, masks=True)
    return out


def test_the_dataset_follows_the_data_contract(rendered):
    dataset = open_dataset(rendered)
    assert [s.name for s in dataset.sequences] == ["tree_01"]
    tree = rendered / "tree_01"
    assert len(list((tree / "frames").glob("*.jpg"))) == 10
    camera = read_camera(tree / "camera.json")
    assert (camera.width, camera.height) == (320, 240)
    truth = read_ground_truth(rendered / "ground_truth.csv", known_trees=["tree_01"])
    fruits = _fruits(tree)
    counted = [f for f in fruits if f["row"] == "target" and f["kind"] == "fruit" and float(f["max_visible"]) >= 0.3]
    assert truth["tree_01"] == len(counted) > 10
    # The scene has all the kinds the pipeline must cope with.
    assert {(f["row"], f["kind"]) for f in fruits} >= {("target", "fruit"), ("background", "fruit"), ("target", "non-fruit")}
    meta = json.loads((rendered / "synth.json").read_text())
    assert "30%" in meta["settings"]["counted_rule"] and meta["counts"] == truth


def test_truth_boxes_are_the_projections_of_the_3d_fruit(rendered):
    tree = rendered / "tree_01"
    camera = read_camera(tree / "camera.json")
    poses = read_poses(tree / "gt" / "poses.csv")
    fruits = {int(f["id"]): f for f in _fruits(tree)}
    mot = _mot(tree)
    assert len(mot) > 50
    for frame, fid, left, top, w, h, *_ in mot:
        f = fruits[int(fid)]
        assert f["row"] == "target" and f["kind"] == "fruit"
        pose = poses[int(frame) - 1]
        cam = pose.rotation @ np.array([float(f["x"]), float(f["y"]), float(f["z"])]) + pose.translation
        u = camera.fx * cam[0] / cam[2] + camera.cx
        v = camera.fy * cam[1] / cam[2] + camera.cy
        r = float(f["radius"]) * camera.fx / cam[2]
        expected = np.clip([u - r, v - r, u + r, v + r], 0, [camera.width, camera.height] * 2)
        assert np.allclose([left, top, left + w, top + h], expected, atol=0.02)


def test_truth_agrees_with_the_rendered_pixels(rendered):
    tree = rendered / "tree_01"
    mot = _mot(tree)
    checked = 0
    for frame, fid, left, top, w, h, _, _, visibility in mot:
        if visibility < 0.95 or w < 8 or left <= 0 or top <= 0 or left + w >= 320 or top + h >= 240:
            continue
        ids = cv2.imread(str(tree / "gt" / "masks" / f"frame_{int(frame):04d}.png"), cv2.IMREAD_UNCHANGED)
        ys, xs = np.nonzero(ids == int(fid))
        # A fully visible fruit's pixels fill its box: centroid at the centre, area that of the disc.
        assert abs(xs.mean() + 0.5 - (left + w / 2)) < 1.0 and abs(ys.mean() + 0.5 - (top + h / 2)) < 1.0
        assert len(xs) == pytest.approx(np.pi * w * h / 4, rel=0.15)
        image = cv2.imread(str(tree / "frames" / f"frame_{int(frame):04d}.jpg"))
        assert image[ys, xs].std() > 3  # textured, not flat
        checked += 1
    assert checked >= 5


def test_visibility_rule_is_configurable(tmp_path):
    counts = {v: render_dataset(tmp_path / str(v), preset("night", visible_min=v, **SMALL), trees=1, frames=6,
                                seed=2)["tree_01"] for v in (0.3, 0.9)}
    assert 0 < counts[0.9] < counts[0.3]


def test_same_seed_same_bytes_and_another_seed_differs(tmp_path):
    p = preset("day", width=160, height=120)
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        render_dataset(tmp_path / name, p, trees=1, frames=3, seed=seed)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b") != _digest(tmp_path / "c")


def test_an_interrupted_render_leaves_no_partial_tree_and_resumes(tmp_path, monkeypatch):
    from fruitapp.synth import dataset as synth_dataset

    p = preset("night", width=160, height=120)
    real = synth_dataset.render_tree
    calls = []

    def failing(out, *args, **kwargs):
        calls.append(out)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(out, *args, **kwargs)

    monkeypatch.setattr(synth_dataset, "render_tree", failing)
    with pytest.raises(KeyboardInterrupt):
        render_dataset(tmp_path / "d", p, trees=2, frames=3, seed=0)
    names = sorted(x.name for x in (tmp_path / "d").iterdir())
    assert names == ["synth.json", "tree_01"]  # tree_02 never appeared half-written
    monkeypatch.setattr(synth_dataset, "render_tree", real)
    first = (tmp_path / "d" / "tree_01" / "frames" / "frame_0001.jpg").stat().st_mtime_ns
    counts = render_dataset(tmp_path / "d", p, trees=2, frames=3, seed=0)
    assert list(counts) == [tree_name(0), tree_name(1)]
    assert len(calls) == 2 and (tmp_path / "d" / "tree_01" / "frames" / "frame_0001.jpg").stat().st_mtime_ns == first
    fresh = render_dataset(tmp_path / "fresh", p, trees=2, frames=3, seed=0)
    assert counts == fresh and _digest(tmp_path / "d" / "tree_02") == _digest(tmp_path / "fresh" / "tree_02")


def test_sfm_registers_a_rendered_tree_with_known_intrinsics(tmp_path):
    from fruitapp.sfm.colmap import reconstruct

    render_dataset(tmp_path / "d", preset("day", width=480, height=360), trees=1, frames=14, seed=3)
    tree = tmp_path / "d" / "tree_01"
    result = reconstruct(tree / "frames", read_camera(tree / "camera.json"), tmp_path / "work")
    assert result.registered_fraction >= 0.9
    assert result.mean_reprojection_error < 1.0
    # The recovered camera path is the rendered one up to a similarity (scale is unknown to SfM).
    truth = np.array([p.centre for p in read_poses(tree / "gt" / "poses.csv")])[result.registered]
    found = np.array([-m[:, :3].T @ m[:, 3] for m in result.cam_from_world[result.registered]])
    a, b = truth - truth.mean(0), found - found.mean(0)
    u, s, vt = np.linalg.svd(b.T @ a)
    rotation = (u @ vt).T
    scale = s.sum() / (b ** 2).sum()
    residual = np.linalg.norm(a - scale * b @ rotation.T, axis=1)
    assert residual.max() < 0.02 * np.ptp(truth[:, 0])


def test_cli_renders_and_names_bad_settings(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["synth", "--preset", "night", "--trees", "1", "--frames", "3", "--size", "160x120",
                 "--set", "fruit_count=(20,30)", "--out", str(out), "-q"]) == 0
    assert (out / "tree_01" / "gt" / "mot_gt.txt").exists()
    assert main(["synth", "--set", "bogus=1", "--out", str(tmp_path / "x")]) == 2
    assert "bogus" in capsys.readouterr().err
    assert main(["synth", "--size", "big", "--out", str(tmp_path / "x")]) == 2
    assert main(["synth", "--fruit", "banana", "--out", str(tmp_path / "x")]) == 2
    assert "banana" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
