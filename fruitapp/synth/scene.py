"""The synthetic orchard: presets, textures and the world-fixed scene of one tree's sequence.

World frame (metres), chosen to match the camera's at the first frame: x along the row (the
direction the camera walks), y down, z away from the camera towards the row. The ground is the plane
``y = camera_height``. Every surface is a textured quad fixed in the world, so structure from motion
sees one consistent scene.

One sequence films one tree of the front ("target") row from one side; the neighbouring trees of
that row are left out (as if the row had gaps), so that the tree's count is well defined. The row
behind is complete and carries its own fruit, seen through the gaps and the canopy. A rendered row
(``build_scene(..., trees=N)``) puts N target trees side by side, ``row_tree_spacing()`` apart, and
every fruit knows its tree (the ``tree`` column of its objects).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

ASSETS = Path(__file__).with_name("assets")
FRUIT_CELL, FOLIAGE_CELL = 64, 128

# Kinds and rows of the scene's countable objects (fruits.csv).
TARGET, BACKGROUND = "target", "background"
FRUIT, NON_FRUIT = "fruit", "non-fruit"


@dataclass(frozen=True)
class SynthPreset:
    """Everything that shapes a rendered orchard; ``fruitapp synth --set NAME=VALUE`` overrides a field."""

    name: str
    width: int = 1280
    height: int = 960
    focal_factor: float = 0.8
    """fx = fy = focal_factor x width (a 64 degree horizontal field of view)."""
    rate_hz: float = 10.0
    speed_mps: float = 0.0
    """Walking speed; 0 = derive it from the frame count so the pass covers the tree (see ``pass_length``)."""
    camera_height: float = 1.4
    row_depth: float = 2.8
    """Camera to the centre of the target row (m)."""
    background_factor: float = 2.5
    """The row behind stands at this multiple of ``row_depth``."""
    canopy: tuple[float, float, float] = (1.3, 1.2, 0.9)
    """Half extents of the canopy (x, y, z) in metres."""
    canopy_centre_height: float = 1.6
    """Height of the canopy's centre above the ground (m)."""
    trellis: bool = False
    """A flat hedge (fruit and leaves in a thin slab) instead of a round crown."""
    clumps: int = 420
    """Foliage quads per tree; each carries a leafy cut-out of a real foliage patch."""
    clump_size: tuple[float, float] = (0.22, 0.42)
    fruit_count: tuple[int, int] = (110, 170)
    fruit_radius: tuple[float, float] = (0.035, 0.045)
    fruit_shell: float = 0.85
    """Share of fruit placed in the outer shell of the canopy (the rest anywhere inside)."""
    fruit_clusters: int = 0
    """Fruit hang in this many clusters per tree, each fruit within ``cluster_spread`` of its cluster's
    centre (touching neighbours, as on a heavy apple tree); 0 = spread over the canopy one by one."""
    cluster_spread: float = 0.09
    """Standard deviation (m) of a fruit's offset from its cluster's centre."""
    background_fruit_factor: float = 1.0
    """Fruit on a background tree relative to a target tree."""
    tree_spacing: float = 3.2
    """Distance between trees of the row behind."""
    row_spacing: float = 0.0
    """Distance between the trees of a rendered row (``--row``); 0 = 1.35 x the canopy's width."""
    non_fruit: int = 5
    """Red decoys per tree: one tag on the trunk and tiny red specks in the canopy."""
    tag_size: tuple[float, float] = (0.06, 0.10)
    """Width and height of the red tag on the trunk (m); a large one is the paper's size-outlier case."""
    tag_height: float = 0.9
    """Height of the tag above the ground (m)."""
    night: bool = False
    """Flash-lit: black sky, light falling off with the square of the distance."""
    jitter_height: float = 0.02
    jitter_angle_deg: float = 1.0
    blur_px: float = 2.5
    """Horizontal motion blur at 1280 px width (scaled with the width)."""
    noise: float = 2.0
    light_jitter: float = 0.05
    jpeg_quality: int = 90
    fruit_texture: str = "apple"
    visible_min: float = 0.3
    """A target fruit counts in ``ground_truth.csv`` when at least this fraction of it shows in at least one frame."""

    def replace(self, **changes) -> SynthPreset:
        return dataclasses.replace(self, **changes)

    @property
    def fx(self) -> float:
        return self.focal_factor * self.width

    def row_tree_spacing(self) -> float:
        return self.row_spacing if self.row_spacing > 0 else 2 * self.canopy[0] * 1.35

    def pass_length(self) -> float:
        """Camera travel: the canopy plus a view width at the canopy's front, so every fruit enters and leaves."""
        front = self.row_depth - self.canopy[2]
        return 2 * self.canopy[0] + front * self.width / self.fx + 0.4


PRESETS = {
    # Dense round crowns in daylight, many fruit of the row behind visible (the paper's oranges).
    "day": SynthPreset(name="day", background_fruit_factor=1.2),
    # A flash-lit trellis at night: a thin flat hedge, dark background (the paper's apples).
    "night": SynthPreset(
        name="night", row_depth=1.6, background_factor=2.6, canopy=(0.75, 1.1, 0.16), canopy_centre_height=1.5,
        trellis=True, clumps=150, clump_size=(0.16, 0.3), fruit_count=(60, 95), fruit_shell=0.0,
        tree_spacing=1.6, night=True, noise=3.0, light_jitter=0.04, blur_px=2.0),
}


def preset(name: str, **overrides) -> SynthPreset:
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[name].replace(**overrides)


# ---------------------------------------------------------------------------------------------------
# Textures


def _cells(path: Path, cell: int, channels: int) -> list[np.ndarray]:
    flags = cv2.IMREAD_UNCHANGED if channels == 4 else cv2.IMREAD_COLOR
    sheet = cv2.imread(str(path), flags)
    if sheet is None:
        raise FileNotFoundError(f"renderer texture missing: {path}")
    cells = []
    for r in range(sheet.shape[0] // cell):
        for q in range(sheet.shape[1] // cell):
            patch = sheet[r * cell:(r + 1) * cell, q * cell:(q + 1) * cell]
            if patch[..., :3].max() > 0:  # the atlas's unused cells are black
                cells.append(np.ascontiguousarray(patch))
    return cells


@lru_cache(maxsize=4)
def fruit_textures(kind: str) -> tuple[np.ndarray, ...]:
    path = ASSETS / f"fruit_{kind}.png"
    if not path.exists():
        kinds = sorted(p.stem.removeprefix("fruit_") for p in ASSETS.glob("fruit_*.png"))
        raise KeyError(f"no fruit texture {kind!r}; choose one of {', '.join(kinds)}")
    return tuple(_cells(path, FRUIT_CELL, 4))


@lru_cache(maxsize=1)
def foliage_patches() -> tuple[np.ndarray, ...]:
    return tuple(_cells(ASSETS / "foliage.jpg", FOLIAGE_CELL, 3))


def leafy_alpha(rng: np.random.Generator, size: int = FOLIAGE_CELL) -> np.ndarray:
    """A cut-out of a clump of leaves: a union of leaf-shaped ellipses within a disc, gaps included."""
    alpha = np.zeros((size, size), np.uint8)
    centre = size / 2
    for _ in range(int(rng.integers(28, 44))):
        r = centre * 0.78 * np.sqrt(rng.uniform())
        angle = rng.uniform(0, 2 * np.pi)
        x, y = centre + r * np.cos(angle), centre + r * np.sin(angle)
        length = rng.uniform(0.09, 0.17) * size
        cv2.ellipse(alpha, (int(x), int(y)), (int(length), int(length * rng.uniform(0.35, 0.55))),
                    float(rng.uniform(0, 180)), 0, 360, 255, -1, cv2.LINE_AA)
    return alpha


def clump_textures(rng: np.random.Generator, count: int = 48) -> list[np.ndarray]:
    patches = foliage_patches()
    out = []
    for _i in range(count):
        rgb = patches[int(rng.integers(len(patches)))]
        rgb = np.rot90(rgb, int(rng.integers(4)))
        out.append(np.dstack([rgb, leafy_alpha(rng)]))
    return out


def bark_texture(rng: np.random.Generator) -> np.ndarray:
    noise = rng.normal(0, 1, (256, 24)).astype(np.float32)
    streaks = cv2.GaussianBlur(noise, (1, 31), sigmaX=0.1, sigmaY=9) * 3 + cv2.GaussianBlur(noise, (3, 3), 0.8)
    base = np.array([52, 68, 88], np.float32)  # grey-brown, BGR
    rgb = np.clip(base + streaks[..., None] * np.array([10, 12, 15], np.float32), 0, 255).astype(np.uint8)
    return np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])


def tag_texture(rng: np.random.Generator) -> np.ndarray:
    """A red plastic tree tag: fruit colour, wrong shape and size."""
    rgb = np.empty((40, 24, 3), np.uint8)
    rgb[:] = (40, 30, 200)
    rgb = np.clip(rgb.astype(np.int16) + rng.integers(-12, 12, rgb.shape), 0, 255).astype(np.uint8)
    cv2.circle(rgb, (12, 6), 3, (30, 30, 30), -1)
    return np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])


def ground_texture(rng: np.random.Generator, night: bool) -> np.ndarray:
    """Grass and soil, tileable: real foliage patches darkened and mixed with brown, 1 texel = 1 cm."""
    patches = foliage_patches()
    tile = np.zeros((512, 512, 3), np.float32)
    for r in range(4):
        for q in range(4):
            patch = np.rot90(patches[int(rng.integers(len(patches)))], int(rng.integers(4))).astype(np.float32)
            tile[r * 128:(r + 1) * 128, q * 128:(q + 1) * 128] = patch
    soil = np.array([60, 85, 105], np.float32)
    noise = np.tile(rng.uniform(0, 1, (512, 512)).astype(np.float32), (3, 3))  # blur a 3x3 tiling: stays tileable
    mix = cv2.GaussianBlur(noise, (0, 0), 20)[512:1024, 512:1024]
    mix = np.clip((mix - mix.mean()) * 8 + 0.4, 0, 0.85)[..., None]
    tile = tile * 0.8 * (1 - mix) + soil * mix
    return np.clip(tile * (0.7 if night else 1.0), 0, 255).astype(np.uint8)


def far_foliage_texture(rng: np.random.Generator) -> np.ndarray:
    """Woods far behind the orchard: blurred foliage patches with a ragged tree line as alpha."""
    patches = foliage_patches()
    rows, cols = 3, 24
    sheet = np.zeros((rows * 128, cols * 128, 3), np.uint8)
    for r in range(rows):
        for q in range(cols):
            sheet[r * 128:(r + 1) * 128, q * 128:(q + 1) * 128] = np.rot90(patches[int(rng.integers(len(patches)))],
                                                                         int(rng.integers(4)))
    sheet = (cv2.GaussianBlur(sheet, (0, 0), 1.5).astype(np.float32) * 0.75).astype(np.uint8)
    line = cv2.GaussianBlur(rng.uniform(0, 1, (1, sheet.shape[1])).astype(np.float32), (0, 0), 25)[0]
    line = (line - line.min()) / max(float(np.ptp(line)), 1e-6)
    top = (line * 0.55 * sheet.shape[0]).astype(int)
    alpha = (np.arange(sheet.shape[0])[:, None] >= top[None, :]).astype(np.uint8) * 255
    return np.dstack([sheet, cv2.GaussianBlur(alpha, (5, 5), 0)])


# ---------------------------------------------------------------------------------------------------
# Scene


@dataclass
class Scene:
    """World-fixed textured quads (centre +- u +- v) and the table of countable objects."""

    centres: np.ndarray   # (N, 3)
    u: np.ndarray         # (N, 3) half extent along the texture's x
    v: np.ndarray         # (N, 3) half extent along the texture's y
    texture: np.ndarray   # (N,) index into textures
    gain: np.ndarray      # (N,) brightness of the surface
    object_id: np.ndarray  # (N,) 1-based row of ``objects`` for countable quads, 0 for everything else
    textures: list[np.ndarray]
    objects: dict[str, np.ndarray]
    """Columns of fruits.csv: id, x, y, z, radius, row, kind (one entry per countable quad)."""
    tree_x: float
    ground_y: float
    ground: np.ndarray
    far: dict | None


class _Builder:
    def __init__(self) -> None:
        self.quads: list[tuple] = []
        self.textures: list[np.ndarray] = []
        self.objects: list[tuple] = []

    def texture(self, image: np.ndarray) -> int:
        self.textures.append(image)
        return len(self.textures) - 1

    def quad(self, centre, u, v, texture: int, gain: float, obj: tuple | None = None) -> None:
        object_id = 0
        if obj is not None:
            self.objects.append(obj)
            object_id = len(self.objects)
        self.quads.append((centre, u, v, texture, gain, object_id))


def _facing_quad(rng: np.random.Generator, half: float, tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Half-axes of a square quad whose normal leans at most ``tilt_deg`` away from the camera axis."""
    spin = rng.uniform(0, 2 * np.pi)
    u = np.array([np.cos(spin), np.sin(spin), 0.0])
    v = np.array([-np.sin(spin), np.cos(spin), 0.0])
    tilt = np.radians(rng.uniform(-tilt_deg, tilt_deg, 2))
    rx = np.array([[1, 0, 0], [0, np.cos(tilt[0]), -np.sin(tilt[0])], [0, np.sin(tilt[0]), np.cos(tilt[0])]])
    ry = np.array([[np.cos(tilt[1]), 0, np.sin(tilt[1])], [0, 1, 0], [-np.sin(tilt[1]), 0, np.cos(tilt[1])]])
    rot = ry @ rx
    return rot @ u * half, rot @ v * half


def _canopy_points(rng: np.random.Generator, count: int, p: SynthPreset, shell: float, lo: float) -> np.ndarray:
    """Offsets from the canopy centre; ``shell`` of them in the outer layer (radial fraction > lo)."""
    radii = np.array(p.canopy)
    if p.trellis:  # a flat hedge: an ellipse in x, y, uniform through the slab's thickness
        angle = rng.uniform(0, 2 * np.pi, count)
        r = np.sqrt(rng.uniform(0, 1, count))
        return np.stack([r * np.cos(angle) * radii[0], r * np.sin(angle) * radii[1],
                         rng.uniform(-1, 1, count) * radii[2]], axis=1)
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    outer = rng.uniform(size=count) < shell
    frac = np.where(outer, rng.uniform(lo, 1.0, count), rng.uniform(0, 1, count) ** (1 / 3) * lo)
    return direction * frac[:, None] * radii


def _add_tree(b: _Builder, rng: np.random.Generator, p: SynthPreset, x: float, z: float, row: str,
              clump_tex: list[int], fruit_tex: list[int], bark: int, decoys: tuple[int, int] | None,
              tree: str = "") -> None:
    ground_y = p.camera_height
    centre = np.array([x, ground_y - p.canopy_centre_height, z])
    far = row == BACKGROUND
    radii = np.array(p.canopy)
    # Deeper inside the canopy is darker (self-shadowing); the far row gets bigger, fewer clumps.
    clumps = int(p.clumps * (0.45 if far else 1.0))
    size_scale = 1.5 if far else 1.0
    for offset in _canopy_points(rng, clumps, p, shell=0.85, lo=0.55):
        half = rng.uniform(*p.clump_size) * size_scale / 2
        u, v = _facing_quad(rng, half, 55)
        depth_in = (offset[2] + radii[2]) / (2 * radii[2])
        gain = rng.uniform(0.8, 1.1) * (1 - 0.45 * depth_in)
        b.quad(centre + offset, u, v, clump_tex[int(rng.integers(len(clump_tex)))], gain)
    # Trunk from the ground into the canopy, and (in a trellis) nothing else: the wires are too thin to matter.
    trunk_top = centre[1] + 0.2
    half_h = (ground_y - trunk_top) / 2
    b.quad(np.array([x, trunk_top + half_h, z - 0.02]), np.array([0.07, 0, 0]), np.array([0, half_h, 0]), bark,
           0.9 * rng.uniform(0.85, 1.1))
    # Fruit, kept apart from each other.
    lo, hi = p.fruit_count
    n_fruit = int(round(rng.integers(lo, hi + 1) * (p.background_fruit_factor if far else 1.0)))
    placed = np.zeros((0, 4))
    attempts = 0
    clusters = _canopy_points(rng, p.fruit_clusters, p, shell=p.fruit_shell, lo=0.8) * 0.9 if p.fruit_clusters else None
    while len(placed) < n_fruit and attempts < n_fruit * 40:
        attempts += 1
        if clusters is None:
            offset = _canopy_points(rng, 1, p, shell=p.fruit_shell, lo=0.8)[0] * 0.95
        else:  # around a cluster's centre, kept inside the canopy's ellipsoid
            offset = clusters[int(rng.integers(len(clusters)))] + rng.normal(0, p.cluster_spread, 3)
            offset /= max(1.0, float(np.linalg.norm(offset / radii)) / 0.97)
        radius = rng.uniform(*p.fruit_radius)
        position = centre + offset
        if np.any(np.linalg.norm(placed[:, :3] - position, axis=1) < placed[:, 3] + radius + 0.01):
            continue
        placed = np.vstack([placed, np.append(position, radius)])
        u, v = _facing_quad(rng, radius, 0)
        depth_in = (offset[2] + radii[2]) / (2 * radii[2])
        gain = rng.uniform(0.85, 1.1) * (1 - 0.35 * depth_in)
        b.quad(position, u, v, fruit_tex[int(rng.integers(len(fruit_tex)))], gain,
               (position[0], position[1], position[2], radius, row, FRUIT, tree))
    if decoys is None:
        return
    tag, n_specks = decoys
    half_w, half_h = p.tag_size[0] / 2, p.tag_size[1] / 2
    position = np.array([x + 0.042 + half_w, ground_y - p.tag_height, z - 0.03])
    b.quad(position, np.array([half_w, 0, 0]), np.array([0, half_h, 0]), tag, 1.0,
           (position[0], position[1], position[2], max(half_w, half_h), row, NON_FRUIT, tree))
    for offset in _canopy_points(rng, n_specks, p, shell=1.0, lo=0.85):
        radius = rng.uniform(0.005, 0.009)
        u, v = _facing_quad(rng, radius, 0)
        position = centre + offset
        b.quad(position, u, v, fruit_tex[int(rng.integers(len(fruit_tex)))], 1.0,
               (position[0], position[1], position[2], radius, row, NON_FRUIT, tree))


def row_tree_name(index: int) -> str:
    return f"tree_{index + 1:02d}"


def build_scene(p: SynthPreset, rng: np.random.Generator, trees: int = 1) -> Scene:
    """The target tree at x = 0 (a row: ``trees`` of them from x = 0 on) with the row behind, in world
    coordinates."""
    b = _Builder()
    clump_tex = [b.texture(t) for t in clump_textures(rng)]
    fruit_tex = [b.texture(t) for t in fruit_textures(p.fruit_texture)]
    bark = b.texture(bark_texture(rng))
    tag = b.texture(tag_texture(rng))
    target_xs = np.arange(trees) * p.row_tree_spacing()
    for i, x in enumerate(target_xs):
        _add_tree(b, rng, p, float(x), p.row_depth, TARGET, clump_tex, fruit_tex, bark, (tag, max(p.non_fruit - 1, 0)),
                  row_tree_name(i) if trees > 1 else "")
    # The row behind: every tree whose canopy can enter the view during the pass.
    z_back = p.row_depth * p.background_factor
    reach = p.pass_length() / 2 + z_back * p.width / (2 * p.fx) + p.canopy[0] * 1.5
    offset = rng.uniform(0, p.tree_spacing)
    xs = np.arange(-reach - offset, reach + target_xs[-1] + p.tree_spacing, p.tree_spacing)
    for x in xs:
        _add_tree(b, rng, p, float(x + rng.normal(0, 0.1)), z_back + rng.normal(0, 0.1), BACKGROUND,
                  clump_tex, fruit_tex, bark, None)
    centres, u, v, tex, gain, oid = (np.array(c) for c in zip(*b.quads))
    objects = {
        "id": np.arange(1, len(b.objects) + 1),
        "x": np.array([o[0] for o in b.objects]), "y": np.array([o[1] for o in b.objects]),
        "z": np.array([o[2] for o in b.objects]), "radius": np.array([o[3] for o in b.objects]),
        "row": np.array([o[4] for o in b.objects]), "kind": np.array([o[5] for o in b.objects]),
        "tree": np.array([o[6] if len(o) > 6 else "" for o in b.objects]),
    }
    far = None
    if not p.night:  # woods far behind the orchard under a daylight sky
        far = {"texture": far_foliage_texture(rng), "z": 35.0, "width": 120.0, "top": p.camera_height - 9.0}
    return Scene(centres=centres.astype(np.float64), u=u.astype(np.float64), v=v.astype(np.float64),
                 texture=tex.astype(np.int32), gain=gain.astype(np.float32), object_id=oid.astype(np.int32),
                 textures=b.textures, objects=objects, tree_x=0.0, ground_y=p.camera_height,
                 ground=ground_texture(rng, p.night), far=far)
