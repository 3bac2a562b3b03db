"""Every export of a counted run, one writer each (a name, a file suffix, a MIME type): the report,
counts.csv, the XLSX, the trees' GeoJSON and MOTChallenge tracks. The dashboard's Export button and
``fruitapp export`` both write through here, so a file means the same wherever it was made.

Each writer writes through the one safe writer (core.atomic), inside ``root`` where one is given
(the run folder, for the dashboard's ``RUN/exports``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core.atomic import atomic_write_bytes
from ..core.config import CorrectConfig, HarvestConfig
from ..core.errors import FruitappError, InputError
from ..core.types import Fate
from ..count.counting import TreeView, fruit_tracks, track_fates
from ..inputs.datasets import open_dataset
from ..metrics.mot import mot_text
from ..metrics.tables import counts_csv_text
from ..run.session import LoadedRun
from .blockmap import TreePositions, report_block, tree_positions, trees_geojson
from .provenance import made_with, made_with_line
from .report_html import report_html
from .review import draw_fates
from .rowview import middle_frame, neighbours
from .spreadsheet import xlsx_bytes

REPORT_THUMBNAILS = 6
"""Trees with a picture in the report (the first ones; a block's report stays a few MB)."""
REPORT_THUMBNAIL_WIDTH = 420


class NotExported(FruitappError):
    """A format that cannot be made from this run (no positions in degrees for the map): says why."""


@dataclass(frozen=True)
class ExportInputs:
    """What an export is made from: a loaded run at the rules and yield settings in use."""

    loaded: LoadedRun
    correct: CorrectConfig
    harvest: HarvestConfig
    views: dict[str, TreeView]
    positions: TreePositions | None = None
    thumbnails: Mapping[str, bytes] = field(default_factory=dict)
    """tree -> a JPEG of one of its frames with the fruit in fate colours, for the report."""

    @functools.cached_property  # read once per export: every file of it says the same
    def made(self) -> dict[str, str]:
        """What made the numbers (provenance.made_with), carried by every export in the file itself."""
        return made_with(self.loaded.run.read_history(), self.loaded.config.segment.model, self.correct, self.dataset,
                         tuple(v.min_age for v in self.views.values()))

    @property
    def dataset(self) -> str:
        return str(self.loaded.dataset)


@dataclass(frozen=True)
class Writer:
    name: str
    """``fruitapp export --format NAME``."""
    suffix: str
    """The end of an exported file's name (a folder's for MOT)."""
    mime: str
    words: str
    render: Callable[[ExportInputs], bytes | dict[str, bytes]]
    """The file's bytes (a folder's files by name, for MOT), or NotExported saying why not."""

    def write(self, inputs: ExportInputs, path: Path, root: Path | None = None,
              rendered: bytes | dict[str, bytes] | None = None) -> Path:
        """The export at ``path`` (inside ``root`` where given), through the one safe writer."""
        data = self.render(inputs) if rendered is None else rendered
        for name, content in (data.items() if isinstance(data, dict) else [("", data)]):
            atomic_write_bytes(path / name if name else path, content, root)
        return path


def _csv(inputs: ExportInputs) -> bytes:
    results = [v.result for v in inputs.views.values()]
    return counts_csv_text(results, inputs.correct, inputs.loaded.info.row_trees(), inputs.made).encode("utf-8")


def _report(inputs: ExportInputs) -> bytes:
    config = dataclasses.replace(inputs.loaded.config, correct=inputs.correct, harvest=inputs.harvest)
    return report_html(inputs.views, inputs.correct, config, inputs.dataset, dict(inputs.thumbnails),
                       report_block(inputs.views, inputs.positions), made_with_line(inputs.made)).encode("utf-8")


def _xlsx(inputs: ExportInputs) -> bytes:
    return xlsx_bytes(inputs.views, inputs.correct, inputs.harvest, inputs.dataset, inputs.made)


def _geojson(inputs: ExportInputs) -> bytes:
    positions = inputs.positions
    if positions is None or positions.latlon is None:
        raise NotExported("no map file: the trees' positions are row numbers and metres; give positions.csv as "
                          "tree,lat,lon for one" if positions is not None else
                          "no map file: add positions.csv (tree,lat,lon) or film with GPS in the frames' EXIF for one")
    collection = {**trees_geojson(inputs.views, positions), "made_with": inputs.made}  # a foreign member (RFC 7946)
    return (json.dumps(collection, indent=1) + "\n").encode("utf-8")


def _mot(inputs: ExportInputs) -> dict[str, bytes]:
    """``<tree>.txt`` each (TrackEval's layout for a tracker's sequences): the counted fruit's tracks at
    the track age in use, a tree of a row in its row's frame numbers."""
    return {f"{tree}.txt": mot_text(fruit_tracks(inputs.loaded.outputs[tree]).tracks, view.min_age).encode("utf-8")
            for tree, view in inputs.views.items()}


WRITERS: dict[str, Writer] = {w.name: w for w in (
    Writer("report", "_report.html", "text/html", "the report (one HTML file: tables, charts, rules)", _report),
    Writer("csv", "_counts.csv", "text/csv", "counts.csv: a row per tree", _csv),
    Writer("xlsx", "_counts.xlsx", "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet",
           "the spreadsheet: trees, calibres, rules", _xlsx),
    Writer("geojson", "_trees.geojson", "application/geo+json", "the trees on the farm's map (WGS84)", _geojson),
    Writer("mot", "_mot", "text/plain", "MOTChallenge tracks of the counted fruit, a file per tree", _mot),
)}
DASHBOARD_FORMATS = ("csv", "report", "xlsx", "geojson")
"""What the dashboard's Export offers for download."""


def file_stem(dataset_name: str) -> str:
    """An export's name: the dataset's (safe characters only) and today's date."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", dataset_name).strip("._") or "dataset"
    return f"{stem}_{time.strftime('%Y-%m-%d')}"


def free_stem(folder: Path, dataset_name: str, formats=DASHBOARD_FORMATS) -> str:
    """:func:`file_stem`, or with ``_2``, ``_3``... where an export of that name is already there: an
    export never replaces another silently (two exports of one day are two sets of files)."""
    stem, n = file_stem(dataset_name), 1
    candidate = stem
    while any(os.path.lexists(folder / f"{candidate}{WRITERS[name].suffix}") for name in formats):
        n += 1
        candidate = f"{stem}_{n}"
    return candidate


def write_exports(inputs: ExportInputs, folder: Path, formats=DASHBOARD_FORMATS, root: Path | None = None,
                  rendered: Mapping[str, bytes] | None = None) -> tuple[dict[str, Path], dict[str, str]]:
    """Each format's file in ``folder``, named by :func:`free_stem` (``rendered``: formats already made):
    (format -> path written, format -> why not)."""
    stem = free_stem(folder, inputs.loaded.dataset.name, formats)
    written, skipped = {}, {}
    for name in formats:
        writer = WRITERS[name]
        path = folder / f"{stem}{writer.suffix}"
        try:
            written[name] = writer.write(inputs, path, root, (rendered or {}).get(name))
        except NotExported as why:
            skipped[name] = str(why)
    return written, skipped


def fate_frame(loaded: LoadedRun, views: Mapping[str, TreeView], tree: str, index: int, image: np.ndarray,
               fates_of: Callable[[str], Mapping], shown=None, highlight: int | None = None) -> np.ndarray:
    """Frame ``index`` of a counted tree with its tracks boxed in their fates' colours (``shown``: the
    fates drawn, all by default), the fruit predicted there from their 3D place circled thinly, its
    row's neighbours named."""
    counted = fruit_tracks(loaded.outputs[tree])
    return draw_fates(image, counted.tracks, index, fates_of(tree), tuple(Fate) if shown is None else shown, highlight,
                      neighbours(loaded, views, tree, fates_of), bridged=counted)


def jpeg(image: np.ndarray, width: int, quality: int = 85) -> bytes:
    scale = width / image.shape[1]
    image = cv2.resize(image, (width, max(1, round(image.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    return cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes()


def report_thumbnails(loaded: LoadedRun, views: Mapping[str, TreeView]) -> dict[str, bytes]:
    """The report's pictures without a page: each of the first trees' middle frame, read from the dataset."""
    dataset = open_dataset(loaded.dataset)
    fates: dict[str, Mapping] = {}

    def fates_of(tree: str) -> Mapping:
        if tree not in fates:
            fates[tree] = track_fates(fruit_tracks(loaded.outputs[tree]).tracks, views[tree])
        return fates[tree]

    out = {}
    for tree in list(views)[:REPORT_THUMBNAILS]:
        source = dataset.sequence(tree).open(step=loaded.config.input.frame_step)
        index = middle_frame(loaded, tree)
        image = source.frame(min(index, len(source) - 1)).image
        out[tree] = jpeg(fate_frame(loaded, views, tree, index, image, fates_of), REPORT_THUMBNAIL_WIDTH, quality=70)
    return out


def export_run(run: Path, fmt: str, out: Path, correct: CorrectConfig | None = None,
               harvest: HarvestConfig | None = None) -> Path:
    """``fruitapp export``: one format of a counted run at its own rules (or ``correct``/``harvest``) to ``out``."""
    if fmt not in WRITERS:
        raise InputError(f"unknown export format {fmt!r}; one of {', '.join(WRITERS)}")
    loaded = LoadedRun(run)
    correct = correct or loaded.config.correct
    harvest = harvest or loaded.config.harvest
    views = loaded.count(correct, harvest)
    positions = None
    if fmt in ("report", "geojson"):
        try:
            positions = tree_positions(open_dataset(loaded.dataset))
        except FruitappError:
            if fmt == "geojson":
                raise
    thumbnails = report_thumbnails(loaded, views) if fmt == "report" else {}
    return WRITERS[fmt].write(ExportInputs(loaded, correct, harvest, views, positions, thumbnails), Path(out))
