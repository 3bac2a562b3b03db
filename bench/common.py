"""What the benchmarks share: where the repository, the real photos and the results are; the rendered
orchards they count and the renderer's truth they score against; timing; this machine's description;
and the result files that ``python -m bench docs`` assembles into docs/BENCHMARKS.md."""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import importlib.util
import json
import os
import platform
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"
"""The real labelled photos beside the checkout (the segmentation and fine-tuning benchmarks need them)."""
APPLES = SHARED / "applebbch81"
GREEN_APPLES = SHARED / "applebbch76"
"""Green apples (BBCH 76) of the same orchard group; 13 of their trees are also in APPLES (red, BBCH 81)."""
PEARS = SHARED / "pear640"
DEMO = REPO / "data_samples" / "demo"
WEIGHTS = REPO / "fruitapp" / "segment" / "weights"
FAST_MODEL = WEIGHTS / "apple_fcn8s.pt"
ACCURATE_MODEL = WEIGHTS / "apple_lite0.pt"
APPLES_MODEL = WEIGHTS / "apples_fcn8s.pt"
CENTRES_MODEL = WEIGHTS / "apple_centres.pt"
APPLES_CENTRES_MODEL = WEIGHTS / "apples_centres.pt"
ACCURATE_CENTRES_MODEL = WEIGHTS / "apple_lite0_centres.pt"
RESULTS = REPO / "docs" / "benchmarks"
"""One Markdown file per benchmark result, written when the benchmark runs (``write_result``)."""
TEST_TREES = 10
"""Apple trees held out of training: the shipped model never saw them."""
GREEN_TEST_TREES = 20
"""Green-apple trees held out of training besides TEST_TREES."""


def changed(settings, items: list[str]):
    """``settings`` (a config dataclass) with each ``NAME=VALUE`` of ``items`` changed (``--set``)."""
    for item in items:
        key, _, text = item.partition("=")
        settings = dataclasses.replace(settings, **{key: ast.literal_eval(text)})
    return settings


def size(text: str) -> tuple[int, int]:
    """``"1280x960"`` -> ``(1280, 960)``."""
    width, height = (int(v) for v in text.lower().split("x"))
    return width, height


# ---------------------------------------------------------------------------------------------------
# Real photos


def held_out_trees(trees, seed: int = 0) -> set[str]:
    """The TEST_TREES trees held out of training with ``seed`` (the shipped model's split)."""
    return set(np.random.default_rng(seed).choice(sorted(trees), TEST_TREES, replace=False).tolist())


def apple_split(seed: int = 0, items=None):
    """(training items, test items, test trees) of the labelled apple photos, whole trees held out."""
    from fruitapp.segment.labels import load_labelled_images
    from fruitapp.segment.samples import group_of

    items = load_labelled_images(APPLES / "images", APPLES / "labels") if items is None else items
    test = held_out_trees({group_of(i.image_path) for i in items}, seed)
    return ([i for i in items if group_of(i.image_path) not in test],
            [i for i in items if group_of(i.image_path) in test], test)


def apple_sets_split(seed: int = 0):
    """Both apple sets, whole trees held out of both: (training items, {"red": test items, "green": test
    items}, held-out trees). The red test tiles are ``apple_split``'s; a tree held out in one set is held
    out in the other too (13 trees were photographed at both ripening stages)."""
    from fruitapp.segment.labels import load_labelled_images
    from fruitapp.segment.samples import group_of

    red = load_labelled_images(APPLES / "images", APPLES / "labels")
    green = load_labelled_images(GREEN_APPLES / "images", GREEN_APPLES / "labels")
    _, red_test, red_trees = apple_split(seed, red)
    green_trees = sorted({group_of(i.image_path) for i in green} - red_trees)
    held = red_trees | set(np.random.default_rng(seed).choice(green_trees, GREEN_TEST_TREES, replace=False).tolist())
    train = [i for i in red + green if group_of(i.image_path) not in held]
    return train, {"red": red_test, "green": [i for i in green if group_of(i.image_path) in held]}, held


def pear_items():
    from fruitapp.segment.labels import load_labelled_images

    return load_labelled_images(PEARS / "images", PEARS / "labels")


# ---------------------------------------------------------------------------------------------------
# Rendered orchards and their truth


def rendered_orchard(work: Path, preset: str, frame_size: str, trees: int, frames: int, seed: int) -> Path:
    """``trees`` rendered trees of ``frames`` frames under ``work`` (kept: a second call reuses them)."""
    from fruitapp.synth import preset as synth_preset
    from fruitapp.synth import render_dataset

    width, height = size(frame_size)
    data = Path(work) / f"{preset}_{frame_size}_{frames}_{seed}"
    render_dataset(data, synth_preset(preset, width=width, height=height), trees=trees, frames=frames, seed=seed)
    return data


def orchard_datasets(data: Path, presets=("day", "night"), seeds=(1, 2, 3)) -> list[Path]:
    """The folders ``python -m bench orchards`` renders: ``DATA/<preset>_s<seed>``."""
    return [Path(data) / f"{p}_s{s}" for p in presets for s in seeds]


def orchard_runs(data: Path, presets=("day", "night"), seeds=(1, 2, 3)) -> list[Path]:
    """Their runs, counted with the defaults: ``DATA/runs/<preset>_s<seed>``."""
    return [Path(data) / "runs" / d.name for d in orchard_datasets(data, presets, seeds)]


def render_and_count(data: Path, presets, seeds, trees: int, frames: int, frame_size: str) -> None:
    """Render the benchmark orchards with ``fruitapp synth`` and count them with ``fruitapp count``."""
    for dataset, run in zip(orchard_datasets(data, presets, seeds), orchard_runs(data, presets, seeds)):
        preset, seed = dataset.name.split("_s")
        cli = [sys.executable, "-m", "fruitapp.cli"]
        subprocess.run([*cli, "synth", "--preset", preset, "--seed", seed, "--trees", str(trees), "--frames", str(frames),
                        "--size", frame_size, "--out", str(dataset), "-q"], check=True)
        subprocess.run([*cli, "count", str(dataset), "--out", str(run), "-q"], check=True)


def label_tracks(tracks, mot: np.ndarray) -> dict[int, int]:
    """track id -> the rendered fruit whose MOT box holds its centre most often (0: none)."""
    by_frame = {int(f): mot[mot[:, 0] == f] for f in np.unique(mot[:, 0])}
    out = {}
    for t in tracks:
        votes = Counter()
        for frame, (cx, cy) in zip(t.frames, t.centers):
            rows = by_frame.get(int(frame) + 1)
            if rows is None:
                continue
            inside = (rows[:, 2] <= cx) & (cx <= rows[:, 2] + rows[:, 4]) & (rows[:, 3] <= cy) & (cy <= rows[:, 3] + rows[:, 5])
            votes.update(rows[inside, 1].astype(int).tolist() or [0])
        out[t.track_id] = votes.most_common(1)[0][0] if votes else 0
    return out


def truth_boxes(tree_folder: Path, visible: float) -> dict[int, np.ndarray]:
    """0-based frame -> (n, 4) boxes (x1, y1, x2, y2) of the tree's own fruit seen at least ``visible``
    (the rendered ``gt/mot_gt.txt``)."""
    rows = np.loadtxt(Path(tree_folder) / "gt" / "mot_gt.txt", delimiter=",", ndmin=2)
    rows = rows[rows[:, 8] >= visible]
    boxes = np.column_stack([rows[:, 2], rows[:, 3], rows[:, 2] + rows[:, 4], rows[:, 3] + rows[:, 5]])
    return {int(f) - 1: boxes[rows[:, 0] == f] for f in np.unique(rows[:, 0])}


def fit_similarity(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (scale, R, t) minimising |target - (s R source + t)|: pycolmap's estimate_sim3d (the same
    least-squares fit as Umeyama's, to 1e-15)."""
    import pycolmap

    found = pycolmap.estimate_sim3d(np.asarray(source, np.float64), np.asarray(target, np.float64))
    if found is None:
        raise ValueError("no similarity fits these points (fewer than 3, or all on a line)")
    return float(found.scale), found.rotation.matrix(), np.asarray(found.translation)


def stage_seconds(run: Path, reduce: Callable[[list[float]], float] = sum) -> dict[str, float]:
    """Seconds per stage of a finished run (its trees' ``*.done.json``), summed over the trees."""
    seconds: dict[str, list[float]] = {}
    for marker in sorted((Path(run) / "trees").glob("*/*.done.json")):
        seconds.setdefault(marker.name.split(".")[0], []).append(json.loads(marker.read_text())["seconds"])
    return {stage: float(reduce(values)) for stage, values in seconds.items()}


# ---------------------------------------------------------------------------------------------------
# Timing


class Stopwatch:
    seconds = 0.0


@contextlib.contextmanager
def stopwatch() -> Iterator[Stopwatch]:
    """``with stopwatch() as watch: ...``; then ``watch.seconds``."""
    watch = Stopwatch()
    started = time.perf_counter()
    try:
        yield watch
    finally:
        watch.seconds = time.perf_counter() - started


def per_call_ms(call: Callable[[], object], repeats: int, warmup: int = 1,
                reduce: Callable[[list[float]], float] = np.median) -> float:
    """Milliseconds a call takes: ``reduce`` (default the median) of ``repeats`` timed calls after ``warmup``."""
    for _ in range(warmup):
        call()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        times.append(1000 * (time.perf_counter() - started))
    return float(reduce(times))


def child_json(code: str, *args: object, env: dict[str, str] | None = None) -> dict:
    """Run ``code`` in a fresh Python process (``sys.argv[1:]`` = ``args``); its last stdout line, as JSON."""
    done = subprocess.run([sys.executable, "-c", code, *map(str, args)], env=env, capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def with_omp_policy(policy: str | None) -> dict[str, str]:
    """This process's environment with ``OMP_WAIT_POLICY`` set to ``policy`` (None: torch's default)."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if policy:
        env["OMP_WAIT_POLICY"] = policy
    return env


# ---------------------------------------------------------------------------------------------------
# This machine


def machine() -> str:
    """E.g. "2 cores of an AMD EPYC (native bfloat16), no GPU": what the result files name."""
    model, flags = "", set()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = (part.strip() for part in line.partition(":"))
            if key == "model name" and not model:
                model = value
            elif key == "flags" and not flags:
                flags = set(value.split())
    model = model or platform.processor() or platform.machine()
    extras = ["native bfloat16"] if flags & {"avx512_bf16", "amx_bf16"} else []
    torch = sys.modules.get("torch")
    gpu = torch.cuda.get_device_name(0) if torch is not None and torch.cuda.is_available() else "no GPU"
    article = "an" if model[:1].lower() in "aeiou" else "a"
    return f"{os.cpu_count()} cores of {article} {model}" + "".join(f" ({e})" for e in extras) + f", {gpu}"


def today() -> str:
    return time.strftime("%Y-%m-%d")


def tests_module(name: str) -> ModuleType:
    """A helper module of tests/ (e.g. ``browserkit``), loaded from its file: tests/ is not a package."""
    path = REPO / "tests" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"fruitapp_tests_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------------------------------
# Result files


def result_text(title: str, about: str, body: str, command: str, ran_on: str) -> str:
    """A result file: its section title, what it measures, the tables, the command and where it ran."""
    return (f"### {title}\n\n{about.strip()}\n\n{body.strip()}\n\n"
            f"- Command: `{command}`\n- Machine: {ran_on}\n")


def write_result(key: str, text: str, folder: Path = RESULTS) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.md"
    path.write_text(text, encoding="utf-8")
    return path


def place_frame(source: Path, target: Path) -> None:
    """A frame of one rendered sequence reused in another: a hard link where the file system allows
    one, a copy otherwise (a symbolic link would lead out of the dataset, which fruitapp refuses)."""
    import shutil

    try:
        os.link(source, target)
    except OSError:
        shutil.copy2(source, target)
