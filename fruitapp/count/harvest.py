"""From counts to yield: each counted fruit's diameter in millimetres, its mass, a tree's kilograms
and its calibre classes.

The 3D model is up to an unknown scale, so a size needs one number from the user:
- **a caliper mean** (``calipers.csv`` rows of the tree, else ``harvest.fruit_diameter_mm``): the
  tree's counted fruit get diameters in proportion to their raw sizes, with that mean. Segmentation's
  habit of drawing blobs a little inside the fruit's edge cancels out.
- **the camera's distance to the canopy** (``harvest.camera_distance_m``): metres per model unit =
  that distance / the counted fruit's median depth; a diameter is then the blob's radius x depth /
  focal length. Blobs drawn inside the edge make these diameters small (docs/BENCHMARKS.md says how much).

A fruit's raw size is ``Landmarks.sizes``: an upper percentile over its frames of pixel area x
depth^2, so sqrt(size / pi) / focal is its radius in model units, little swayed by the frames where
leaves hide part of it. Mass is a sphere of that diameter times ``harvest.density_g_cm3``. Counted
fruit that could not be placed in 3D get the tree's mean mass.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..core.config import HarvestConfig
from ..core.types import CameraIntrinsics, Reason
from .counting import TreeView

SOURCE_CALIPER_TREE = "calipers (tree)"
SOURCE_CALIPER = "one caliper mean for every tree"
SOURCE_DISTANCE = "camera distance"
UNCERTAINTY = {
    SOURCE_CALIPER_TREE: "a fruit's diameter within about 5 mm (median error), a tree's mean within 2-4% "
                         "(mostly the sampling error of 20 measured fruit), its kg within about 6%",
    SOURCE_DISTANCE: "a fruit's diameter within about 7 mm (median error), but a tree's mean off by up to 15% "
                     "and its kg by up to 50%: measure a caliper sample where the yield matters",
}
"""What the sizes are worth, per source, as measured on held-out rendered orchards (bench/bench_harvest.py,
docs/BENCHMARKS.md); the dashboard and the report quote it."""
UNCERTAINTY[SOURCE_CALIPER] = UNCERTAINTY[SOURCE_CALIPER_TREE]


@dataclass(frozen=True)
class TreeHarvest:
    """One tree's sizes and yield under the thresholds in use."""

    tree: str
    source: str
    """Which number gave the sizes their unit (one of the ``SOURCE_`` names)."""
    diameters_mm: np.ndarray
    """Diameter of every counted fruit placed in 3D."""
    fruit: int
    """Counted fruit (the corrected count), placed in 3D or not."""
    kg: float
    """All the counted fruit's mass: the measured ones, plus the tree's mean for the unplaced."""

    @property
    def mean_mm(self) -> float:
        return float(self.diameters_mm.mean()) if len(self.diameters_mm) else float("nan")

    @property
    def sd_mm(self) -> float:
        return float(self.diameters_mm.std(ddof=1)) if len(self.diameters_mm) > 1 else float("nan")

    def classes(self, width_mm: float) -> dict[str, int]:
        """Fruit per calibre class ``"70-75"`` (lower bound included), from the smallest to the largest."""
        return calibre_classes(self.diameters_mm, width_mm)


def calibre_classes(diameters_mm: np.ndarray, width_mm: float) -> dict[str, int]:
    if not len(diameters_mm):
        return {}
    low = math.floor(float(diameters_mm.min()) / width_mm)
    high = math.floor(float(diameters_mm.max()) / width_mm)
    bins = np.floor(diameters_mm / width_mm).astype(int)
    return {f"{k * width_mm:g}-{(k + 1) * width_mm:g}": int((bins == k).sum()) for k in range(low, high + 1)}


def sphere_grams(diameters_mm: np.ndarray, density_g_cm3: float) -> np.ndarray:
    return density_g_cm3 * math.pi / 6 * (np.asarray(diameters_mm, float) / 10.0) ** 3


def _placed(view: TreeView) -> np.ndarray | None:
    """Which of the tree's landmarks are counted fruit placed in 3D with a size (None without a model)."""
    correction = view.correction
    if correction is None or view.result.sfm_mode == "failed":
        return None
    landmarks = correction.landmarks
    return (correction.kept & landmarks.localized & np.isfinite(landmarks.sizes) & (landmarks.sizes > 0)
            & (correction.reasons != Reason.UNLOCALIZED))


def placed_radius_units(view: TreeView, focal_px: float) -> np.ndarray | None:
    """The radii of the tree's counted, placed fruit in the 3D model's units (None without a model)."""
    placed = _placed(view)
    return None if placed is None else np.sqrt(view.correction.landmarks.sizes[placed] / math.pi) / focal_px


def tree_harvest(view: TreeView, config: HarvestConfig, focal_px: float,
                 calipers_mm: list[float] | None = None, reference_radius: float | None = None) -> TreeHarvest | None:
    """The tree's sizes and yield, or None when nothing gives the model a unit (or no 3D model).
    ``reference_radius``: the mean radius (model units) a typed caliper mean stands for; the tree's
    own by default, its row's for a tree of a row (one 3D model, so its trees' sizes stay apart)."""
    radius_units = placed_radius_units(view, focal_px)
    if radius_units is None:
        return None
    if calipers_mm:
        source, mean = SOURCE_CALIPER_TREE, float(np.mean(calipers_mm))
    elif config.fruit_diameter_mm is not None:
        source, mean = SOURCE_CALIPER, config.fruit_diameter_mm
    elif config.camera_distance_m is not None:
        source, mean = SOURCE_DISTANCE, None
    else:
        return None
    if not len(radius_units):
        diameters = np.zeros(0)
    elif mean is not None:
        diameters = mean * radius_units / (reference_radius or radius_units.mean())
    else:
        depth = float(np.median(view.correction.landmarks.depths[_placed(view)]))
        diameters = 2 * radius_units * (1000.0 * config.camera_distance_m / depth)
    diameters = _with_spread(diameters, _spread(diameters, calipers_mm, config))
    grams = sphere_grams(diameters, config.density_g_cm3)
    fruit = view.result.corrected
    unplaced = max(fruit - len(diameters), 0)
    total = float(grams.sum() + unplaced * (grams.mean() if len(grams) else 0.0))
    return TreeHarvest(view.result.tree, source, diameters, fruit, total / 1000.0)


MIN_SAMPLE_FOR_SPREAD = 5
"""A caliper sample of this many fruit or more tells the real spread of the diameters."""


def _spread(diameters: np.ndarray, calipers_mm: list[float] | None, config: HarvestConfig) -> float:
    """The standard deviation the tree's diameters really have: the caliper sample's, else the
    typical coefficient of variation of a crop (``harvest.diameter_cv``) times their mean."""
    if calipers_mm and len(calipers_mm) >= MIN_SAMPLE_FOR_SPREAD:
        return float(np.std(calipers_mm, ddof=1))
    return config.diameter_cv * float(diameters.mean()) if len(diameters) else 0.0


def _with_spread(diameters: np.ndarray, spread: float) -> np.ndarray:
    """Each fruit's estimate carries measurement noise on top of the crop's own spread (a blob's
    edge moves by a pixel or two), so the estimates spread wider than the fruit do, which would fill
    the outer calibre classes and inflate the mass (it goes with the cube of the diameter). Pulled
    towards their mean until their spread is the real one; never pushed apart."""
    if len(diameters) < 2:
        return diameters
    observed = float(diameters.std(ddof=1))
    if observed <= spread or observed == 0:
        return diameters
    mean = float(diameters.mean())
    return mean + (diameters - mean) * (spread / observed)


def harvest(views: Mapping[str, TreeView], config: HarvestConfig, focal_px: Mapping[str, float],
            calipers: Mapping[str, list[float]] | None = None, rows: Mapping[str, str] | None = None
            ) -> dict[str, TreeHarvest]:
    """Every tree's sizes and yield (the trees without a unit for their model are left out).
    ``rows``: tree -> its row, for the trees filmed in one: a typed caliper mean is the row's mean,
    so its trees keep the differences its one 3D model sees (it is not given to each tree)."""
    calipers = calipers or {}
    reference = _row_radii(views, focal_px, rows or {})
    found = {tree: tree_harvest(view, config, focal_px[tree], calipers.get(tree), reference.get(tree))
             for tree, view in views.items()}
    return {tree: h for tree, h in found.items() if h is not None}


def _row_radii(views: Mapping[str, TreeView], focal_px: Mapping[str, float], rows: Mapping[str, str]) -> dict[str, float]:
    """Tree -> the mean radius of its row's placed fruit (model units), for the trees of a row."""
    pooled: dict[str, list[np.ndarray]] = {}
    for tree, view in views.items():
        radii = placed_radius_units(view, focal_px[tree]) if tree in rows else None
        if radii is not None and len(radii):
            pooled.setdefault(rows[tree], []).append(radii)
    means = {row: float(np.concatenate(parts).mean()) for row, parts in pooled.items()}
    return {tree: means[row] for tree, row in rows.items() if row in means and tree in views}


def focal_px(camera: CameraIntrinsics | None, image_size: tuple[int, int]) -> float:
    """The focal length the landmarks were measured with: camera.json's, or the documented guess."""
    if camera is not None:
        return float((camera.fx + camera.fy) / 2)
    width, height = image_size
    return float(CameraIntrinsics.guess(max(int(width), 1), max(int(height), 1)).fx)


def with_harvest(views: Mapping[str, TreeView], config: HarvestConfig, focal: Mapping[str, float],
                 calipers: Mapping[str, list[float]] | None = None, rows: Mapping[str, str] | None = None
                 ) -> dict[str, TreeView]:
    """``views`` with each tree's diameter, kilograms and calibre classes in its result (where a
    caliper mean or the camera distance gives the 3D model a unit; ``rows`` as for :func:`harvest`)."""
    found = harvest(views, config, focal, calipers, rows)
    out = {}
    for tree, view in views.items():
        h = found.get(tree)
        if h is None:
            out[tree] = view
            continue
        result = dataclasses.replace(view.result, mean_diameter_mm=None if not len(h.diameters_mm) else round(h.mean_mm, 1),
                                     kg=round(h.kg, 2), calibres=h.classes(config.class_width_mm), size_source=h.source)
        out[tree] = dataclasses.replace(view, result=result)
    return out
