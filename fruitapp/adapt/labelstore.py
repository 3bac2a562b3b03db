"""A dataset's own labels and models, kept in the dataset folder so they travel with it.

Layout (beside the tree folders; neither is a sequence, so the dataset still lists only its trees)::

    DATASET/labels/images/<tree>__frame-00012.jpg  the labelled frame (12: the page's frame 12) (a copy of the file, or a video frame)
    DATASET/labels/circles/<tree>__frame-00012.svg one <circle cx cy r> per fruit (the paper's label.ag format)
    DATASET/models/<name>.pt (+ .pt.card.md)       models fine-tuned on those labels
    DATASET/models/chosen.json                     {"model": "<name>.pt"}: the model the dataset is counted with

``fruitapp train --images DATASET/labels/images --labels DATASET/labels/circles`` reads the labels as
they are, and splits them by tree (the part of the name before ``__frame``).
"""

from __future__ import annotations

import dataclasses
import glob
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from ..core.errors import InputError
from ..core.files import inside, present, read_bytes, read_text
from ..inputs.datasets import Dataset
from ..segment.labels import load_labelled_images, read_svg_circles
from ..segment.samples import LABEL_NAME

LABELS_DIR = "labels"
IMAGES_DIR = "images"
CIRCLES_DIR = "circles"
MODELS_DIR = "models"
CHOICE_FILE = "chosen.json"
FRAME_FILE_LIMIT = 512 * 1024 * 1024
"""A frame copied into labels/ is read whole first: more than this is no frame of an orchard video."""


@dataclass(frozen=True)
class Circle:
    """One labelled fruit, in the frame's pixels."""

    x: float
    y: float
    r: float

    def as_list(self) -> list[float]:
        return [round(self.x, 1), round(self.y, 1), round(self.r, 1)]


def label_stem(tree: str, index: int) -> str:
    """The file name of frame ``index`` (from 0) of a tree: numbered from 1, as the page shows it."""
    return f"{tree}__frame-{index + 1:05d}"


def _older_stem(tree: str, index: int) -> str:
    """The name earlier versions gave the same frame (its index from 0), still read."""
    return f"{tree}__frame{index:05d}"


def label_index(match) -> int:
    """The frame index (from 0) of a :data:`LABEL_NAME` match, whichever way it was numbered."""
    return int(match.group("index")) - (1 if match.group("numbered") else 0)


def images_dir(root: Path) -> Path:
    return Path(root) / LABELS_DIR / IMAGES_DIR


def circles_dir(root: Path) -> Path:
    return Path(root) / LABELS_DIR / CIRCLES_DIR


def models_dir(root: Path) -> Path:
    return Path(root) / MODELS_DIR


def svg_text(circles: list[Circle], width: int, height: int) -> str:
    rows = "".join(f'  <circle cx="{c.x:.1f}" cy="{c.y:.1f}" r="{max(c.r, 0.5):.1f}" />\n' for c in circles)
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}">\n{rows}</svg>\n')


def checked_circles(circles, width: int, height: int) -> list[Circle]:
    """Circles from the page (``[x, y, r]`` lists or dicts) as :class:`Circle`; a bad one is an error
    naming it, so nothing half-valid is written."""
    out = []
    for i, c in enumerate(circles):
        try:
            x, y, r = (float(c[k]) for k in ("x", "y", "r")) if isinstance(c, dict) else (float(v) for v in c)
        except (TypeError, ValueError, KeyError) as exc:
            raise InputError(f"circle {i + 1} is not x, y, r numbers ({exc})") from None
        if not all(np.isfinite([x, y, r])) or r <= 0 or not (0 <= x <= width and 0 <= y <= height):
            raise InputError(f"circle {i + 1} ({x:g}, {y:g}, r {r:g}) is outside the {width}x{height} frame "
                             "or has no radius")
        out.append(Circle(x, y, r))
    return out


def save_frame_labels(dataset: Dataset, tree: str, index: int, circles, frame_image: np.ndarray,
                      frame_file: Path | None = None) -> Path:
    """Write one frame's labels: the image first, then its SVG, each whole or not at all (an image
    left without its SVG by a crash is not read as a frame without fruit: see :func:`labelled_items`).
    An image-folder frame is copied byte for byte; a video frame is written as JPEG. Returns the SVG's path."""
    height, width = frame_image.shape[:2]
    checked = checked_circles(circles, width, height)
    stem = label_stem(tree, index)
    images, svgs = images_dir(dataset.root), circles_dir(dataset.root)
    try:
        images.mkdir(parents=True, exist_ok=True)
        svgs.mkdir(parents=True, exist_ok=True)
        for folder in (images, svgs):  # no label written through a link out of the dataset
            inside(dataset.root, folder, lambda why, f=folder: InputError(f"cannot save labels here: {why}", f))
        for old in images.glob(f"{glob.escape(stem)}.*"):
            if frame_file is None or old.suffix.lower() != frame_file.suffix.lower():
                old.unlink()
        for old in (*images.glob(f"{glob.escape(_older_stem(tree, index))}.*"),
                    svgs / f"{_older_stem(tree, index)}.svg"):  # renamed, not kept twice
            old.unlink(missing_ok=True)
        if frame_file is not None and frame_file.is_file():
            target = images / f"{stem}{frame_file.suffix.lower()}"
            if not target.is_file():
                frame_bytes = read_bytes(frame_file, lambda why: InputError(why, frame_file), limit=FRAME_FILE_LIMIT)
                atomic_write_bytes(target, frame_bytes, dataset.root)
        else:
            ok, data = cv2.imencode(".jpg", frame_image, [cv2.IMWRITE_JPEG_QUALITY, 95])
            if not ok:
                raise InputError("could not encode the frame as JPEG", images / f"{stem}.jpg")
            atomic_write_bytes(images / f"{stem}.jpg", data.tobytes(), dataset.root)
        path = svgs / f"{stem}.svg"
        atomic_write_text(path, svg_text(checked, width, height), dataset.root)
    except OSError as exc:
        raise InputError(f"cannot save labels ({exc.strerror}); is the dataset folder writable?",
                         Path(exc.filename or dataset.root)) from exc
    return path


def read_frame_labels(root: Path, tree: str, index: int) -> list[Circle] | None:
    """The saved circles of one frame, or None when it has no labels."""
    path = circles_dir(root) / f"{label_stem(tree, index)}.svg"
    if not path.is_file():
        path = circles_dir(root) / f"{_older_stem(tree, index)}.svg"
    if not path.is_file():
        return None
    labels = read_svg_circles(path)
    return [Circle(float(x), float(y), float((rx + ry) / 2)) for x, y, rx, ry in labels.ellipses]


def labelled_frames(root: Path) -> dict[str, list[int]]:
    """Tree -> the indices of its labelled frames (sorted)."""
    found: dict[str, list[int]] = {}
    folder = circles_dir(root)
    if folder.is_dir():
        for path in folder.glob("*.svg"):
            match = LABEL_NAME.match(path.stem)
            if match:
                found.setdefault(match.group("tree"), []).append(label_index(match))
    return {tree: sorted(set(indices)) for tree, indices in sorted(found.items())}


def labelled_items(root: Path):
    """The dataset's labelled frames as ``fruitapp train`` reads them (frames without an SVG are skipped:
    an image copied just before a crash is not a frame with no fruit)."""
    images, svgs = images_dir(root), circles_dir(root)
    if not svgs.is_dir() or not any(svgs.glob("*.svg")):
        return []
    items = load_labelled_images(images, svgs)
    labelled = {p.stem for p in svgs.glob("*.svg")}
    return [item for item in items if item.image_path.stem in labelled]


# -- the dataset's models -------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelEntry:
    """A model the dataset can be counted with."""

    name: str
    path: Path
    f1: float | None
    """Validation F1 on held-out labelled frames (scale 1.0), from its card; None if unknown."""
    note: str


def dataset_models(root: Path) -> list[ModelEntry]:
    """The dataset's fine-tuned models, newest first."""
    folder = models_dir(root)
    if not folder.is_dir():
        return []
    entries = []
    for path in sorted(folder.glob("*.pt"), key=lambda p: p.stat().st_mtime, reverse=True):
        card_path = Path(str(path) + ".json")
        card = {}
        if card_path.is_file():
            try:
                card = json.loads(read_text(card_path, lambda why, p=card_path: InputError(why, p), limit=1 << 20))
            except (InputError, ValueError, RecursionError):
                card = {}
            card = card if isinstance(card, dict) else {}
        f1 = card.get("after_f1")
        note = (f"trained on {card.get('train_frames', '?')} labelled frames, {card.get('created', '')}"
                if card else "no card")
        entries.append(ModelEntry(path.stem, path, float(f1) if isinstance(f1, (int, float)) else None, note))
    return entries


def write_model_summary(path: Path, summary: dict) -> None:
    """The few numbers the model list shows, beside the model (the full card is in the .pt and .card.md)."""
    atomic_write_json(Path(str(path) + ".json"), summary)


SHIPPED_CHOICES = {
    "fast": "the shipped red-apple model (default)",
    "accurate": "the shipped model with a pretrained encoder",
    "apples": "the shipped model for red and green apples",
    "centres": "the shipped red-apple model that marks each fruit's centre",
    "apples-centres": "the shipped red-and-green model that marks each fruit's centre",
    "accurate-centres": "the shipped pretrained-encoder model that marks each fruit's centre",
}
"""The shipped models a dataset may count with (``segment.infer.NAMED_MODELS``), as the page names them."""


def chosen_model(root: Path) -> str | None:
    """The model chosen for this dataset in the dashboard: a shipped model's name or the absolute path
    of one of its models/; None when none was chosen (the config's model is used)."""
    path = models_dir(root) / CHOICE_FILE
    if not present(path):
        return None
    inside(root, path, lambda why: InputError(why, path))
    text = read_text(path, lambda why: InputError(f"cannot read the model choice ({why})", path), limit=1 << 16)
    try:
        name = json.loads(text).get("model")
    except (ValueError, AttributeError, RecursionError):
        raise InputError("not a JSON object with a 'model' name; delete it to use the configured model", path) from None
    if name in SHIPPED_CHOICES:
        return name
    if not isinstance(name, str) or "/" in name or "\\" in name or name.startswith("."):
        raise InputError(f"'model' must be {', '.join(SHIPPED_CHOICES)} or a file name in {MODELS_DIR}/, got {name!r}", path)
    model = models_dir(root) / name
    if present(model):
        inside(root, model, lambda why: InputError(why, model))
    if not model.is_file():
        raise InputError(f"the chosen model {name} is not in {models_dir(root)}; choose another or delete this file",
                         path)
    return str(model.resolve())


def choose_model(root: Path, model: str | Path) -> None:
    """Count the dataset with ``model``: a name of SHIPPED_CHOICES or a file in its models/."""
    if str(model) not in SHIPPED_CHOICES and Path(model).resolve().parent != models_dir(root).resolve():
        raise InputError(f"a dataset's own model must be in {models_dir(root)}", Path(model))
    name = str(model) if str(model) in SHIPPED_CHOICES else Path(model).name
    try:
        models_dir(root).mkdir(parents=True, exist_ok=True)
        inside(root, models_dir(root), lambda why: InputError(f"cannot save the model choice: {why}", models_dir(root)))
        atomic_write_json(models_dir(root) / CHOICE_FILE, {"model": name}, root)
    except OSError as exc:
        raise InputError(f"cannot save the model choice ({exc.strerror})", models_dir(root)) from exc


def with_dataset_model(config, root: Path):
    """``config`` counting with the dataset's chosen model, when one was chosen; and a note saying so."""
    chosen = chosen_model(root)
    if chosen == "fast":
        chosen = None  # the default's own spelling, so a cache counted with the default stays valid
    if chosen is None and not (models_dir(root) / CHOICE_FILE).is_file() or chosen == config.segment.model:
        return config, ""
    return (dataclasses.replace(config, segment=dataclasses.replace(config.segment, model=chosen)),
            f"counting with the model chosen for this dataset: {Path(chosen or 'fast').name}")


def model_label(entry: ModelEntry) -> str:
    f1 = f"F1 {entry.f1:.2f}" if entry.f1 is not None else "F1 unknown"
    return f"{entry.name} ({f1}; {entry.note})"
