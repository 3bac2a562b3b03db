"""Render a dataset that follows the data contract, with exact truth beside every sequence.

Layout written (each tree folder appears whole or not at all)::

    OUT/ground_truth.csv            tree,count (the counted-in-truth rule below)
    OUT/positions.csv               tree,row,position_m (the trees along one row)
    OUT/calipers.csv                optional (--calipers N): tree,diameter_mm of N random fruit per tree
    OUT/synth.json                  preset, seed, every setting, the rule, the renderer version
    OUT/tree_01/frames/frame_0001.jpg ...
    OUT/tree_01/camera.json
    OUT/tree_01/gt/fruits.csv       id,x,y,z,radius,row,kind,max_visible
    OUT/tree_01/gt/mot_gt.txt       MOTChallenge: frame,id,left,top,width,height,1,1,visibility
    OUT/tree_01/gt/poses.csv        frame,image,qw,qx,qy,qz,tx,ty,tz (cam_from_world, COLMAP convention)
    OUT/tree_01/gt/masks/*.png      optional (--masks): 16-bit id of the object seen at each pixel

Counted in the ground truth: a target-row fruit (not a decoy, not the row behind) of which at least
``visible_min`` (default 30%) shows unoccluded inside the image in at least one frame. A MOT box is the
projection of the fruit's sphere (centre +- f r / z) clipped to the image, written for every frame in
which at least ``MOT_MIN_PIXELS`` of a target fruit are visible.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from fruitapp import __version__
from fruitapp.core.atomic import atomic_directory, atomic_write_json, atomic_write_text
from fruitapp.core.errors import InputError
from fruitapp.core.progress import ProgressEvent, no_progress
from fruitapp.core.types import TruthFruit
from fruitapp.synth.render import FrameTruth, Pose, render_frame, trajectory
from fruitapp.synth.scene import FRUIT, TARGET, SynthPreset, build_scene, row_tree_name

RENDERER_VERSION = 1
MOT_MIN_PIXELS = 4


def tree_name(index: int) -> str:
    return f"tree_{index + 1:02d}"


def mot_boxes(truth: FrameTruth, p: SynthPreset) -> tuple[np.ndarray, np.ndarray]:
    """Boxes [left, top, width, height] of the projected spheres, clipped to the image; and a keep mask."""
    x0 = np.clip(truth.centre_px[:, 0] - truth.radius_px[:, 0], 0, p.width)
    x1 = np.clip(truth.centre_px[:, 0] + truth.radius_px[:, 0], 0, p.width)
    y0 = np.clip(truth.centre_px[:, 1] - truth.radius_px[:, 1], 0, p.height)
    y1 = np.clip(truth.centre_px[:, 1] + truth.radius_px[:, 1], 0, p.height)
    boxes = np.stack([x0, y0, x1 - x0, y1 - y0], axis=1)
    keep = (truth.depth > 0) & (boxes[:, 2] > 0) & (boxes[:, 3] > 0)
    return boxes, keep


def render_tree(out: Path, p: SynthPreset, frames: int, seed: int, index: int, *, masks: bool = False,
                progress: Callable[[ProgressEvent], None] = no_progress) -> int:
    """Render one tree's sequence into ``out`` (which must not exist yet); returns its true count."""
    rng = np.random.default_rng([seed, index])
    scene = build_scene(p, rng)
    poses = trajectory(p, frames, rng)
    visible = _render_sequence(out, p, scene, poses, rng, masks, tree_name(index), progress)
    target_fruit = (scene.objects["row"] == TARGET) & (scene.objects["kind"] == FRUIT)
    return int(np.sum(target_fruit & (visible.max(axis=0) >= p.visible_min)))


def _render_sequence(out: Path, p: SynthPreset, scene, poses: list[Pose], rng: np.random.Generator, masks: bool,
                     name: str, progress: Callable[[ProgressEvent], None]) -> np.ndarray:
    """Frames, camera.json and gt/ of one pass into ``out``; returns every object's visible fraction
    in every frame, ``(frames, objects)``."""
    objects = scene.objects
    target_fruit = (objects["row"] == TARGET) & (objects["kind"] == FRUIT)
    visible = np.zeros((len(poses), len(objects["id"])), np.float32)
    mot = io.StringIO()
    (out / "frames").mkdir(parents=True)
    (out / "gt").mkdir()
    if masks:
        (out / "gt" / "masks").mkdir()
    for k, pose in enumerate(poses):
        jpeg, truth = render_frame(scene, pose, p, rng, keep_ids=masks)
        image = f"frame_{k + 1:04d}"
        (out / "frames" / f"{image}.jpg").write_bytes(jpeg)
        if masks:
            cv2.imwrite(str(out / "gt" / "masks" / f"{image}.png"), truth.id_image.astype(np.uint16))
        fraction = truth.visible_fraction
        visible[k] = fraction
        boxes, keep = mot_boxes(truth, p)
        for i in np.flatnonzero(keep & target_fruit & (truth.visible_pixels >= MOT_MIN_PIXELS)):
            left, top, w, h = boxes[i]
            mot.write(f"{k + 1},{objects['id'][i]},{left:.2f},{top:.2f},{w:.2f},{h:.2f},1,1,{fraction[i]:.3f}\n")
        progress(ProgressEvent("render", k + 1, len(poses), tree=name, unit="frame"))
    (out / "gt" / "mot_gt.txt").write_text(mot.getvalue())
    _write_fruits(out / "gt" / "fruits.csv", objects, visible.max(axis=0))
    _write_poses(out / "gt" / "poses.csv", poses)
    camera = {"model": "PINHOLE", "width": p.width, "height": p.height, "fx": p.fx, "fy": p.fx,
              "cx": p.width / 2, "cy": p.height / 2}
    (out / "camera.json").write_text(json.dumps(camera, indent=2) + "\n")
    return visible


@dataclass(frozen=True)
class RowTruth:
    """What a rendered row's trees hold: each tree's own fruit seen in the pass, and what a count of
    each tree's stretch of frames alone should find (every front-row fruit seen in it, neighbours' too)."""

    own: dict[str, int]
    per_sequence: dict[str, int]
    spans: list[tuple[str, int, int]]
    """(tree, first frame, last frame), 0-based and inclusive, as trees.csv."""


def render_row(out: Path, p: SynthPreset, frames: int, seed: int, trees: int, *, masks: bool = False,
               progress: Callable[[ProgressEvent], None] = no_progress) -> RowTruth:
    """One continuous pass past ``trees`` trees of the front row into ``out`` (which must not exist
    yet), ``frames`` frames per tree's width of travel; writes ``trees.csv`` with the frames during
    which the camera is nearer each tree than its neighbours."""
    rng = np.random.default_rng([seed, 1000 + trees])
    spacing = p.row_tree_spacing()
    scene = build_scene(p, rng, trees=trees)
    poses = trajectory(p, frames, rng, row_length=spacing * (trees - 1))
    visible = _render_sequence(out, p, scene, poses, rng, masks, "row", progress)
    objects = scene.objects
    target_fruit = (objects["row"] == TARGET) & (objects["kind"] == FRUIT)
    camera_x = np.array([pose.centre[0] for pose in poses])
    nearest = np.rint(np.clip(camera_x / spacing, 0, trees - 1)).astype(int)
    names = [row_tree_name(i) for i in range(trees)]
    spans = [(name, int(np.flatnonzero(nearest == i)[0]), int(np.flatnonzero(nearest == i)[-1]))
             for i, name in enumerate(names)]
    seen = visible.max(axis=0) >= p.visible_min
    own = {name: int(np.sum(target_fruit & seen & (objects["tree"] == name))) for name in names}
    per_sequence = {name: int(np.sum(target_fruit & (visible[a:b + 1].max(axis=0) >= p.visible_min)))
                    for name, a, b in spans}
    (out / "trees.csv").write_text("tree,start_frame,end_frame\n" + "".join(f"{t},{a},{b}\n" for t, a, b in spans))
    return RowTruth(own, per_sequence, spans)


def _write_fruits(path: Path, objects: dict[str, np.ndarray], max_visible: np.ndarray) -> None:
    """fruits.csv; a row's also names each object's tree (empty for the row behind)."""
    row = bool(objects["tree"].astype(bool).any())
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["id", "x", "y", "z", "radius", "row", "kind", "max_visible"] + (["tree"] if row else []))
        for i in range(len(objects["id"])):
            writer.writerow([int(objects["id"][i]), f"{objects['x'][i]:.5f}", f"{objects['y'][i]:.5f}",
                             f"{objects['z'][i]:.5f}", f"{objects['radius'][i]:.5f}", objects["row"][i],
                             objects["kind"][i], f"{max_visible[i]:.3f}"] + ([objects["tree"][i]] if row else []))


def _write_poses(path: Path, poses: list[Pose]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frame", "image", "qw", "qx", "qy", "qz", "tx", "ty", "tz"])
        for k, pose in enumerate(poses):
            q, t = pose.quaternion_wxyz(), pose.translation
            writer.writerow([k + 1, f"frame_{k + 1:04d}.jpg", *(f"{x:.9f}" for x in q), *(f"{x:.9f}" for x in t)])


def read_poses(path: Path) -> list[Pose]:
    """Poses written by :func:`render_tree` (for tests and evaluation)."""
    from scipy.spatial.transform import Rotation  # lazy: scipy is slow to import

    poses = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            w, x, y, z = (float(row[k]) for k in ("qw", "qx", "qy", "qz"))
            rotation = Rotation.from_quat([x, y, z, w]).as_matrix()
            poses.append(Pose(rotation, np.array([float(row[k]) for k in ("tx", "ty", "tz")])))
    return poses


def read_truth(sequence: str | Path, visible_min: float | None = None) -> dict[int, TruthFruit]:
    """The objects of a rendered sequence (``gt/fruits.csv``) by id, each marked whether it is in the
    ground truth: a target-row fruit seen at least ``visible_min`` (default: the dataset's synth.json,
    else the preset's 0.3)."""
    sequence = Path(sequence)
    if visible_min is None:
        settings = next((d / "synth.json" for d in (sequence, sequence.parent) if (d / "synth.json").is_file()), None)
        preset = json.loads(settings.read_text(encoding="utf-8"))["settings"]["preset"] if settings else {}
        visible_min = float(preset.get("visible_min", SynthPreset(name="x").visible_min))
    with open(sequence / "gt" / "fruits.csv", newline="", encoding="utf-8") as f:
        return {int(r["id"]): TruthFruit(int(r["id"]), r["row"], r["kind"], r["row"] == TARGET and r["kind"] == FRUIT
                                         and float(r["max_visible"]) >= visible_min, r.get("tree") or "")
                for r in csv.DictReader(f)}


def render_dataset(out: str | Path, p: SynthPreset, *, trees: int, frames: int, seed: int = 0, masks: bool = False,
                   calipers: int = 0, progress: Callable[[ProgressEvent], None] = no_progress) -> dict[str, int]:
    """Render ``trees`` sequences into the dataset folder ``out``; returns the true count per tree.

    ``calipers`` > 0 also writes ``calipers.csv``: that many fruit of each tree's own row drawn at
    random and "measured" to the millimetre, as a grower's caliper sample; ``positions.csv`` places
    the trees along one row, ``TREE_SPACING_M`` apart.

    A tree folder that is already complete (same settings, recorded in synth.json) is kept, so an
    interrupted render resumes where it stopped.
    """
    out = Path(out)
    if trees < 1 or frames < 2:
        raise InputError(f"need at least 1 tree and 2 frames, got trees={trees}, frames={frames}", out)
    settings = {"renderer_version": RENDERER_VERSION, "fruitapp": __version__, "seed": seed, "frames": frames,
                "masks": masks, "preset": asdict(p),
                "counted_rule": f"target-row fruit with at least {p.visible_min:.0%} visible in at least one frame"}
    settings, previous = _previous_render(out, settings)
    meta_path = out / "synth.json"
    counts: dict[str, int] = dict(previous.get("counts", {}))
    for index in range(trees):
        name = tree_name(index)
        if name in counts and (out / name / "gt" / "fruits.csv").exists():
            progress(ProgressEvent("trees", index + 1, trees, unit="tree"))
            continue
        with atomic_directory(out / name) as tmp:
            counts[name] = render_tree(tmp, p, frames, seed, index, masks=masks, progress=progress)
        atomic_write_json(meta_path, {"settings": settings, "counts": counts})
        progress(ProgressEvent("trees", index + 1, trees, unit="tree"))
    counts = {name: counts[name] for name in (tree_name(i) for i in range(trees))}
    atomic_write_text(out / "ground_truth.csv", "tree,count\n" + "".join(f"{t},{c}\n" for t, c in counts.items()))
    atomic_write_text(out / "positions.csv", "tree,row,position_m\n" + "".join(
        f"{t},1,{i * TREE_SPACING_M:g}\n" for i, t in enumerate(counts)))
    if calipers > 0:
        atomic_write_text(out / "calipers.csv", caliper_sample(out, list(counts), calipers, seed))
    atomic_write_json(meta_path, {"settings": settings, "counts": counts})
    return counts


def _previous_render(out: Path, settings: dict) -> tuple[dict, dict]:
    """The settings as synth.json keeps them (tuples become lists), and the folder's synth.json when
    it was rendered with these settings (else {}); the folder is created."""
    if out.exists() and not out.is_dir():
        raise InputError("output exists and is not a folder", out)
    settings = json.loads(json.dumps(settings))
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "synth.json"
    previous = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    return settings, previous if previous.get("settings") == settings else {}


TREE_SPACING_M = 3.5
"""Distance between rendered trees in positions.csv (a dense apple planting)."""
ROW_NAME = "row_01"
PER_SEQUENCE_TRUTH_FILE = "ground_truth_per_sequence.csv"


def render_row_dataset(out: str | Path, p: SynthPreset, *, trees: int, frames: int, seed: int = 0, masks: bool = False,
                       calipers: int = 0, progress: Callable[[ProgressEvent], None] = no_progress) -> RowTruth:
    """A dataset of one row (``OUT/row_01`` with ``trees.csv``) past ``trees`` trees; ``frames`` per
    tree's width of travel. ``ground_truth.csv`` holds each tree's own fruit seen in the pass,
    ``ground_truth_per_sequence.csv`` what a count of each tree's frames alone should find. An
    identical finished render is kept."""
    out = Path(out)
    if trees < 2 or frames < 2:
        raise InputError(f"a row needs at least 2 trees and 2 frames per tree, got trees={trees}, frames={frames}", out)
    settings = {"renderer_version": RENDERER_VERSION, "fruitapp": __version__, "seed": seed, "frames_per_tree": frames,
                "row_trees": trees, "masks": masks, "preset": asdict(p),
                "counted_rule": f"a tree's own fruit with at least {p.visible_min:.0%} visible in at least one frame"}
    settings, previous = _previous_render(out, settings)
    meta_path = out / "synth.json"
    if previous and (out / ROW_NAME / "trees.csv").exists():
        truth = RowTruth(previous["counts"], previous["per_sequence"], [tuple(s) for s in previous["spans"]])
    else:
        with atomic_directory(out / ROW_NAME) as tmp:
            truth = render_row(tmp, p, frames, seed, trees, masks=masks, progress=progress)
    atomic_write_text(out / "ground_truth.csv", "tree,count\n" + "".join(f"{t},{c}\n" for t, c in truth.own.items()))
    atomic_write_text(out / PER_SEQUENCE_TRUTH_FILE, "tree,count\n" + "".join(
        f"{t},{c}\n" for t, c in truth.per_sequence.items()))
    atomic_write_text(out / "positions.csv", "tree,row,position_m\n" + "".join(
        f"{t},1,{i * p.row_tree_spacing():g}\n" for i, t in enumerate(truth.own)))
    if calipers > 0:
        atomic_write_text(out / "calipers.csv", caliper_sample(out, list(truth.own), calipers, seed, row=ROW_NAME))
    atomic_write_json(meta_path, {"settings": settings, "counts": truth.own, "per_sequence": truth.per_sequence,
                                  "spans": [list(s) for s in truth.spans]})
    return truth


def caliper_sample(out: Path, trees: list[str], per_tree: int, seed: int, row: str | None = None) -> str:
    """calipers.csv text: ``per_tree`` random own-row fruit of each tree, diameters to the millimetre
    (the trees of ``row`` from its fruits.csv's ``tree`` column)."""
    rng = np.random.default_rng([seed, 7919])
    lines = ["tree,diameter_mm"]
    for tree in trees:
        with open(out / (row or tree) / "gt" / "fruits.csv", newline="") as handle:
            own = [2000 * float(r["radius"]) for r in csv.DictReader(handle) if r["row"] == "target"
                   and r["kind"] == "fruit" and (row is None or r["tree"] == tree)]
        for diameter in rng.choice(own, size=min(per_tree, len(own)), replace=False):
            lines.append(f"{tree},{diameter:.0f}")
    return "\n".join(lines) + "\n"
