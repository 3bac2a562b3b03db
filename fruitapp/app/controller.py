"""The dashboard's state and actions, without widgets: open a dataset, count it in the background,
re-count at new thresholds, draw a tree's frame, export the report.

``app/dashboard.py`` is a thin view over this: it turns widget events into calls here and redraws when
the controller tells its :class:`Listener` that something changed. Tests drive the controller directly.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from pathlib import Path

from ..adapt.labelstore import with_dataset_model
from ..core.config import CorrectConfig, HarvestConfig, PipelineConfig
from ..core.errors import FruitappError, RunCancelled
from ..core.progress import ProgressEvent, no_progress
from ..count.counting import TreeView, fruit_tracks, track_fates
from ..count.fit import fit_rules
from ..inputs.datasets import Dataset, open_dataset
from ..run.batch import count_trees
from ..run.pipeline import overlap_pays
from ..run.runfolder import RunFolder
from ..run.session import LoadedRun, run_dir_for
from ..views.blockmap import PositionsCache
from ..views.provenance import provenance_html
from ..views.review import fruit_crops
from ..views.rowview import middle_frame
from .browse import TreeRow, configured_device, configured_scheduler, data_roots, describe, resolve_inside_roots
from .memory import PageMemory
from .speeds import SPEEDS, speed_of, with_speed

TREE_VIEW_WIDTH = 640


class Listener:
    """What the controller tells its view; every method may be called from the worker thread."""

    def on_progress(self, event: ProgressEvent) -> None:
        """A step of a running count."""

    def on_status(self, text: str) -> None:
        """One line on what the controller is doing or has done."""

    def on_error(self, text: str) -> None:
        """Something failed; ``text`` says what, naming the input."""

    def on_opened(self, dataset: Dataset, rows: list[TreeRow]) -> None:
        """A dataset was opened (nothing counted shown yet)."""

    def on_loaded(self, note: str) -> None:
        """Counts are in memory (a finished run, or one reopened from its cache)."""

    def on_run_finished(self) -> None:
        """The background run ended, whatever its outcome."""


@dataclass(frozen=True)
class ExportedReport:
    """The exported files, named after the dataset and the date."""

    counts: Path
    report: Path
    spreadsheet: Path
    trees_map: Path | None = None
    """The trees as GeoJSON (WGS84) for the farm's map; None where their latitude and longitude are unknown."""
    map_note: str = ""
    """Why there is no map file, in words (empty when there is one)."""


class Controller:
    """One dashboard session: the open dataset, its run in memory, the thresholds in use."""

    def __init__(self, roots: list[Path] | None = None, runs_dir: Path | None = None, listener: Listener | None = None,
                 scheduler: str | None = None):
        self.roots = roots if roots is not None else data_roots()
        self.runs_dir = runs_dir
        self.scheduler = scheduler if scheduler is not None else configured_scheduler()
        """The Dask scheduler runs go to: set where the dashboard is started (``fruitapp app
        --scheduler``), never from the page, so a visitor cannot point it at another local process."""
        self.listener = listener or Listener()
        self.dataset: Dataset | None = None
        self.loaded: LoadedRun | None = None
        self.views: dict[str, TreeView] = {}
        self.correct = CorrectConfig()
        """The thresholds in use (the run's own once one is loaded)."""
        self.harvest = HarvestConfig()
        """The size and yield settings in use (the run's own once one is loaded)."""
        self._worker: threading.Thread | None = None
        self._cancel = False
        self._frame: tuple[str, int, object] | None = None  # (tree, frame index, image) last read
        self._sources: dict = {}  # tree -> its open FrameSource (a video is not reopened per frame)
        self._crops: dict[str, dict[int, bytes]] = {}
        self._fates: dict[str, tuple] = {}  # tree -> (the view they were drawn from, its fates)
        self._positions = PositionsCache()
        self.page: dict[str, str] = {}
        """The tree and tab the page's user left the open run at (page.json), for the page to show again."""
        self.memory = PageMemory(self.runs_dir, self.roots)

    # -- datasets -----------------------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self._worker is not None and self._worker.is_alive()

    def open(self, path: str | Path | None) -> bool:
        """Open a dataset folder; a bad or refused path is reported and the open dataset kept."""
        if not path:
            return False
        if self.running:
            self.listener.on_error("A count is running; cancel it or wait before opening another dataset.")
            return False
        try:
            # The dataset's own rule (core.files) keeps every file it reads inside the dataset.
            dataset = open_dataset(resolve_inside_roots(path, self.roots))
            rows = describe(dataset)
        except FruitappError as exc:
            self.listener.on_error(str(exc))
            return False
        self.dataset = dataset
        self.loaded, self.views, self._frame, self._sources, self._crops, self._fates = None, {}, None, {}, {}, {}
        self.correct, self.harvest = CorrectConfig(), HarvestConfig()
        self.page = {}
        self.memory.remember_dataset(dataset.root)
        self.listener.on_opened(dataset, rows)
        self._reopen_cached()
        return True

    def last_dataset(self) -> Path | None:
        """The dataset opened last on this machine (a reload reopens it), if it is still under the roots."""
        return self.memory.last_dataset()

    @property
    def run_path(self) -> Path:
        if self.dataset is None:
            raise FruitappError("no dataset is open")
        return run_dir_for(self.dataset.root, self.runs_dir)

    def _reopen_cached(self) -> None:
        """A finished run of this dataset opens straight from its cache."""
        self.listener.on_status("Not counted yet: press Count fruit.")
        run = RunFolder(self.run_path)
        if not run.counts_path.is_file():
            return
        try:
            loaded = LoadedRun(run.path)
        except FruitappError as exc:  # e.g. the dataset changed since: say so, never a silent "not counted"
            self.listener.on_error(f"{exc}. Count the fruit again to replace these saved counts.")
            return
        if sorted(loaded.trees) == sorted(self.dataset.trees):
            self._set_loaded(loaded, " ".join(["Opened the saved counts of this dataset.", *loaded.notes]))

    # -- running ------------------------------------------------------------------------------------

    def start_run(self, workers: int = 1, wait: bool = False, speed: str | None = None) -> bool:
        """Count the open dataset in a background thread (``wait`` for tests); False if it cannot start.

        ``speed`` (a ``speeds.SPEEDS`` name) sets the segmentation and SfM settings; None keeps the
        run folder's own."""
        if self.dataset is None or self.running:
            return False
        self._cancel = False
        self.listener.on_status("Starting...")
        self._worker = threading.Thread(target=self._run, args=(workers, self.scheduler, speed), daemon=True)
        self._worker.start()
        if wait:
            self._worker.join()
        return True

    def cancel(self) -> None:
        self._cancel = True
        self.listener.on_status("Cancelling after the current step...")

    def _progress(self, event: ProgressEvent) -> None:
        if self._cancel:
            raise RunCancelled("cancelled from the dashboard")
        self.listener.on_progress(event)

    def _run(self, workers: int, scheduler: str, speed: str | None) -> None:
        try:
            run_path = self.run_path
            config, note = run_config(run_path, self.dataset.root, speed)
            # the rules on the page are the ones counted with: the counts saved are the counts shown
            config = dataclasses.replace(config, correct=self.correct, harvest=self.harvest)
            baseline = sum(v.result.corrected for v in self.views.values()) if self.loaded is not None else None
            if note:
                self.listener.on_status(note[0].upper() + note[1:] + ".")
            batch = count_trees(self.dataset, run_path, config, workers=workers if workers > 1 else None,
                                scheduler=scheduler or None, overlap=overlap_pays(), report=self._progress)
            if batch.failed:
                self.listener.on_error("Not counted: " + "; ".join(f"{t} ({e})" for t, e in batch.failed.items()))
            if baseline is not None:  # the count before, at these very rules: the change line compares like with like
                RunFolder(run_path).note_baseline(baseline)
            self._set_loaded(LoadedRun(run_path, skip_incomplete=True), "Counted.")
        except RunCancelled:
            self.listener.on_status("Cancelled. Finished steps are kept; Count fruit resumes from there.")
        except FruitappError as exc:
            self.listener.on_error(str(exc))
            self.listener.on_status("Stopped by an error (the message in red on this page).")
        except Exception as exc:  # noqa: BLE001 - the page must say what went wrong, not die silently
            self.listener.on_error(f"Unexpected error: {exc!r}")
            self.listener.on_status("Stopped by an error (the message in red on this page).")
        finally:
            self.listener.on_run_finished()

    def _set_loaded(self, loaded: LoadedRun, note: str) -> None:
        self.loaded, self._frame, self._sources, self._crops, self._fates = loaded, None, {}, {}, {}
        self.correct, self.harvest = loaded.config.correct, loaded.config.harvest
        self.correct, self.harvest, self.page, kept = self.memory.restore(loaded, self.correct, self.harvest)
        self.views = loaded.count(self.correct, self.harvest)
        self.listener.on_loaded(f"{note} {kept}" if kept else note)

    def remember(self, **page: str | None) -> None:
        """Keep the tree or tab shown with the run (page.json), so a reload or a return shows them again."""
        self.page.update({k: v for k, v in page.items() if v is not None})
        self._save_page()

    def _save_page(self) -> None:
        if self.loaded is not None and (why := self.memory.save(self.loaded, self.correct, self.harvest, self.page)):
            self.listener.on_error(why)

    # -- thresholds ---------------------------------------------------------------------------------

    def recount(self, **changes) -> dict[str, TreeView]:
        """Re-count every tree from memory with some thresholds changed (``CorrectConfig`` fields);
        nothing is written. A bad combination (e.g. size_max <= size_min) raises ConfigError."""
        self.correct = dataclasses.replace(self.correct, **changes)
        if self.loaded is not None:
            self.views = self.loaded.count(self.correct, self.harvest)
            self._save_page()
        return self.views

    def fit(self, report=None):
        """The counting rules fitted to the trees counted by hand, leave-one-tree-out (``fit.FitResult``);
        nothing changes until the rules are applied."""
        if self.loaded is None:
            raise FruitappError("count the fruit before fitting the rules")
        truth = {t: self.loaded.ground_truth(t) for t in self.loaded.trees if self.loaded.ground_truth(t) is not None}
        return fit_rules(lambda rules: self.loaded.count(rules, self.harvest), self.correct, truth,
                         report=report or no_progress)

    def set_harvest(self, **changes) -> dict[str, TreeView]:
        """Sizes and yield with some ``HarvestConfig`` fields changed (e.g. the caliper mean); a
        bad value raises ConfigError naming the field."""
        self.harvest = dataclasses.replace(self.harvest, **changes)
        if self.loaded is not None:
            self.views = self.loaded.count(self.correct, self.harvest)
            self._save_page()
        return self.views

    # -- one tree -----------------------------------------------------------------------------------

    def frame_count(self, tree: str) -> int:
        tracks = self.tracks(tree)
        return tracks.num_frames if tracks is not None else 0

    def tracks(self, tree: str):
        """The tracks a counted tree's count counts (``count.fruit_tracks``), or None."""
        if self.loaded is None or tree not in self.loaded.outputs:
            return None
        return fruit_tracks(self.loaded.outputs[tree]).tracks

    def fates(self, tree: str) -> dict:
        """Every track of a counted tree with its fate at the thresholds in use (``review.TrackFate``)."""
        if self.loaded is None or tree not in self.views:
            return {}
        view = self.views[tree]
        cached = self._fates.get(tree)
        if cached is None or cached[0] is not view:  # a re-count makes new views: the fates follow
            cached = self._fates[tree] = (view, track_fates(fruit_tracks(self.loaded.outputs[tree]).tracks, view))
        return cached[1]

    def provenance_html(self) -> str:
        """The line over the Counts tab (:func:`provenance_line`); empty before a count."""
        return provenance_line(self.loaded, self.correct, self.views) if self.loaded is not None else ""

    def tree_positions(self):
        """Where the open dataset's trees stand (``blockmap.TreePositions``), or None."""
        return self._positions.read(self.dataset) if self.dataset is not None else None

    def _source(self, tree: str):
        if tree not in self._sources:
            self._sources[tree] = self.dataset.sequence(tree).open(step=self.loaded.config.input.frame_step)
        return self._sources[tree]

    def _read_frame(self, tree: str, index: int):
        if self._frame is None or self._frame[:2] != (tree, index):
            source = self._source(tree)
            self._frame = (tree, index, source.frame(min(index, len(source) - 1)).image)
        return self._frame[2]

    def tree_frame_jpeg(self, tree: str, index: int, width: int = TREE_VIEW_WIDTH, shown=None,
                        highlight: int | None = None, quality: int = 85) -> bytes | None:
        """Frame ``index`` (0-based) of a counted tree with its tracks boxed in their fates' colours
        (``shown``: the fates drawn, all by default), as JPEG; None before a count."""
        from ..views.exports import fate_frame, jpeg  # lazy: plotly is slow to import

        if self.loaded is None or tree not in self.views:
            return None
        drawn = fate_frame(self.loaded, self.views, tree, index, self._read_frame(tree, index), self.fates, shown,
                           highlight)
        return jpeg(drawn, width, quality)

    def fruit_crops(self, tree: str) -> dict[int, bytes]:
        """A JPEG crop of every track of ``tree`` at its best view (read once per tree and kept)."""
        if self.loaded is None or tree not in self.views:
            return {}
        if tree not in self._crops:
            source = self._source(tree)
            self._crops[tree] = fruit_crops(fruit_tracks(self.loaded.outputs[tree]).tracks,
                                            lambda indices: ((f.index, f.image) for f in source.iter_at(indices)))
        return self._crops[tree]

    # -- export -------------------------------------------------------------------------------------

    def export(self) -> ExportedReport | None:
        """counts.csv, summary.json and report.html into the run folder at the thresholds in use, and the
        exports (views.exports) named after the dataset and the date in ``RUN/exports`` (what the download
        offers), each written only inside the run folder; None before a count."""
        return _export(self) if self.loaded is not None else None


def _export(controller: Controller) -> ExportedReport:
    from ..views.exports import (  # lazy: plotly is slow to import
        REPORT_THUMBNAIL_WIDTH,
        REPORT_THUMBNAILS,
        WRITERS,
        ExportInputs,
        write_exports,
    )

    loaded, correct, harvest = controller.loaded, controller.correct, controller.harvest
    loaded.save(correct, harvest)
    views = loaded.count(correct, harvest)
    thumbnails = {tree: jpeg for tree in list(views)[:REPORT_THUMBNAILS] if (jpeg := controller.tree_frame_jpeg(
        tree, middle_frame(loaded, tree), width=REPORT_THUMBNAIL_WIDTH, quality=70))}
    inputs = ExportInputs(loaded, correct, harvest, views, _positions_for_export(controller), thumbnails)
    run = loaded.run.path
    report = WRITERS["report"].render(inputs)  # made once: the run's report.html and its export are one file
    WRITERS["report"].write(inputs, loaded.run.report_path, run, report)
    written, skipped = write_exports(inputs, run / "exports", root=run, rendered={"report": report})
    return ExportedReport(counts=written["csv"], report=written["report"], spreadsheet=written["xlsx"],
                          trees_map=written.get("geojson"), map_note=skipped.get("geojson", "") or (
                              inputs.positions.left_off_note(views) if inputs.positions else ""))


def _positions_for_export(controller: Controller):
    """The trees' positions for the report and the map file; a bad positions.csv costs the export
    those two, said on the page, not the export itself."""
    try:
        return controller.tree_positions()
    except FruitappError as exc:
        controller.listener.on_error(f"{exc} (the report goes out without its block map and the map file)")
        return None


def provenance_line(loaded: LoadedRun, correct: CorrectConfig, views) -> str:
    """The model, speed, rules and time behind the numbers shown, and the change since the count
    before (views.provenance)."""
    speed = speed_of(loaded.config)
    return provenance_html(loaded.run.read_history(), loaded.config.segment.model,
                           SPEEDS[speed].label if speed else None, correct,
                           sum(v.result.corrected for v in views.values()), tuple(v.min_age for v in views.values()))


def run_config(run_path: Path, dataset_root: Path, speed: str | None) -> tuple[PipelineConfig, str]:
    """What the next count of a dataset runs with: its run folder's config (the defaults where none is,
    or it is damaged) at ``speed`` (None: as it is), with the model chosen for the dataset; and a note."""
    try:
        config = RunFolder(run_path).read_config(default=PipelineConfig())
    except FruitappError:
        config = PipelineConfig()
    device = configured_device()
    if device is not None:  # a fact of the machine the page runs on, not of the run
        config = dataclasses.replace(config, segment=dataclasses.replace(config.segment, device=device))
    return with_dataset_model(with_speed(config, speed) if speed else config, dataset_root)
