"""The Voila dashboard: widgets and layout over a :class:`~fruitapp.app.controller.Controller`.

An agronomist picks a dataset (the bundled samples, or a folder under the data roots), presses
Count, watches the progress, then tunes the thresholds; every change re-counts from the cached
tracks and 3D fruit in memory and redraws the tabs. The report (counts.csv and a self-contained HTML
file) is written to the run folder and offered as a download. app.ipynb only calls
:func:`build_dashboard`.

State, the background run and the export live in the controller; this module only shows them.
Each tab is a ``panels.Tab`` (a title, a widget, a ``refresh``), so a new tab plugs in by adding one
to ``Dashboard.tabs_list``.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from ..core.errors import FruitappError
from ..core.printable import printable
from ..core.progress import ProgressEvent
from ..inputs.datasets import Dataset
from .browse import data_roots, find_datasets, problems, rows_html
from .controller import Controller, Listener
from .labeltab import LabelTab
from .panels import CountsTab, DatasetTab, MapTab, ProgressPanel, Quiet, SizeTab, SpeedPicker, Tab
from .rulespanel import FitPanel, ThresholdPanel
from .speeds import DEFAULT_SPEED, speed_of
from .treeview import TreeViewTab
from .yieldtab import YieldTab

HELP_HTML = (
    "<details class='fruitapp-help'><summary><b>How to use this page</b></summary><ol>"
    "<li>Pick a dataset (one folder per tree, each with <code>frames/</code> or a video).</li>"
    "<li>Press <b>Count fruit</b>. The first run finds fruit in every frame, follows them from frame to frame and "
    "builds a 3D model of each tree; it takes a minute or two per tree. Results are kept, so the next time "
    "they open at once.</li>"
    "<li><b>Speed</b>: <i>Real time</i> builds each tree's 3D model from keyframes and counts up to about 2x "
    "sooner; <i>Accurate</i> uses every frame. A count at the other speed redoes the fruit finding and the "
    "3D models (the tracking too); the counting rules stay.</li>"
    "<li>Move the sliders on the left: the counts, the charts and the 3D map follow at once.</li>"
    "<li>Press <b>Export report</b> for counts.csv and an HTML report you can keep or share.</li>"
    "<li>Not your fruit? On the <b>Label</b> tab, correct the model's guesses on a few frames and fine-tune it: "
    "the dataset is then counted with its own model.</li></ol></details>")
CSS = """<style>
.fruitapp table.fruitapp-summary, .fruitapp table.fruitapp-trees, .fruitapp table.fruitapp-counts {border-collapse:collapse;margin:6px 0}
.fruitapp table td, .fruitapp table th {border:1px solid #ccc;padding:3px 10px;text-align:right}
.fruitapp table th:first-child, .fruitapp table td:first-child {text-align:left}
.fruitapp table thead th {background:#f3f3f3}
.fruitapp .bad {color:#b00}
.fruitapp table.fruitapp-counts td, .fruitapp table.fruitapp-counts th {padding:3px 6px;font-size:92%}
.fruitapp table.fruitapp-counts tr.fruitapp-note td {text-align:left;color:#555;font-size:85%;border-top:none;padding-left:18px}
/* A button never shrinks below its words ("Count fr...", "Apply fitted rul..."); a row of them wraps. */
.fruitapp .widget-button, .fruitapp .widget-toggle-button {flex-shrink:0; min-width:max-content}
.fruitapp .fruitapp-buttons {flex-wrap:wrap; row-gap:4px}
/* The frame player's stop button sent the view back to frame 1, losing the frame a grower paused on:
   play/pause is kept (ipywidgets 8's Play: a play/pause button, then stop, then repeat). */
.fruitapp .fruitapp-play button:has(i.fa-stop), .fruitapp .fruitapp-play button:nth-child(2) {display:none}
/* A compact header: at 1024 x 768 the tabs start in the first half of the screen. */
.fruitapp h2.fruitapp-title {margin:2px 0 4px;font-size:1.3em}
.fruitapp h2.fruitapp-title small {font-size:60%;font-weight:normal;color:#555;margin-left:10px}
.fruitapp details.fruitapp-help summary {margin:0}
.fruitapp .fruitapp-message p {margin:2px 0}
</style>"""


class Dashboard(Listener, Quiet):
    """The widget tree over a :class:`Controller`. ``widget`` is what the notebook displays."""

    def __init__(self, roots: list[Path] | None = None, runs_dir: Path | None = None, show_map: bool = True):
        import ipywidgets as w  # lazy: ipywidgets is slow to import

        self.controller = Controller(roots if roots is not None else data_roots(), runs_dir, listener=self)
        self.selected_tree: str | None = None

        datasets = find_datasets(self.controller.roots)
        self.dataset_picker = w.Dropdown(options=[(_label(self.controller.roots, p), str(p)) for p in datasets],
                                         value=str(datasets[0]) if datasets else None,
                                         description="Dataset", layout=w.Layout(width="420px"))
        self.path_box = w.Text(placeholder="or type a folder path under the data roots", layout=w.Layout(width="360px"))
        self.open_button = w.Button(description="Open", tooltip="open the folder typed on the left")
        self.run_button = w.Button(description="Count fruit", button_style="success", icon="play",
                                   tooltip="find, follow and count the fruit of every tree (kept for next time)")
        self.cancel_button = w.Button(description="Cancel", icon="stop", disabled=True,
                                      tooltip="stop after the current step; finished steps are kept")
        self.speed_picker = SpeedPicker()
        self.speed, self.speed_help = self.speed_picker.dropdown, self.speed_picker.help
        self.workers = w.BoundedIntText(value=1, min=1, max=64, description="Trees at once",
                                        tooltip="more than 1 counts that many trees at once on this computer (a local Dask cluster)",
                                        style={"description_width": "initial"}, layout=w.Layout(width="180px"))
        scheduler = self.controller.scheduler
        self.scheduler = w.HTML(f"Trees are counted on the computers of <code>{html.escape(scheduler)}</code> (a Dask "
                                "cluster; the run folder must be shared)" if scheduler else
                                "<span title='other computers can count trees too: start the dashboard with "
                                "fruitapp app --scheduler tcp://HOST:PORT (a Dask cluster)'>Trees counted at once run "
                                "on this computer.</span>")
        self.status = w.HTML()
        self.progress = ProgressPanel(self.status, lambda: self.controller.running)
        self.message = w.HTML()
        self.message.add_class("fruitapp-message")
        self.tree_picker = w.Dropdown(description="Tree", options=[])
        self.export_button = w.Button(description="Export report", icon="download", disabled=True,
                                      tooltip="write counts.csv and report.html to the run folder")
        self.download = w.HTML()
        self.thresholds = ThresholdPanel(self)
        self.fit_panel = FitPanel(self, self.thresholds)

        self.counts_tab, self.size_tab = CountsTab(self), SizeTab(self)
        self.tree_tab, self.map_tab, self.dataset_tab = TreeViewTab(self), MapTab(self, show_map), DatasetTab(self)
        self.yield_tab, self.label_tab = YieldTab(self), LabelTab(self)
        self.tabs_list: list[Tab] = [self.counts_tab, self.size_tab, self.tree_tab, self.map_tab, self.yield_tab,
                                     self.dataset_tab, self.label_tab]
        self.tabs = w.Tab(children=[t.widget for t in self.tabs_list], layout=w.Layout(flex="1 1 auto", min_width="600px"))
        for i, tab in enumerate(self.tabs_list):
            self.tabs.set_title(i, tab.title)

        header = w.HTML(CSS + "<h2 class='fruitapp-title'>fruitapp: fruit counts per tree <small>data roots: "
                        f"{html.escape(', '.join(map(str, self.controller.roots)))}</small></h2>" + HELP_HTML)
        # parallel runs are for many trees: below the rules, not in the header a grower reads first
        many = w.Accordion(children=[w.VBox([self.workers, self.scheduler])], titles=("Many trees: parallel runs",))
        many.selected_index = None
        panel = w.VBox([w.HTML("<b>Counting rules</b>"), *self.thresholds.rows, self.fit_panel.widget, w.HTML("<hr>"),
                        self.export_button, self.download, many],
                       layout=w.Layout(width="360px", min_width="360px", padding="0 12px 0 0"))
        self.widget = w.VBox([
            header,
            w.HBox([self.dataset_picker, self.path_box, self.open_button]),
            w.HBox([self.run_button, self.speed, self.cancel_button, self.progress.widget]).add_class("fruitapp-buttons"),
            self.status,
            self.speed_help,
            self.message,
            w.HBox([panel, self.tabs]),
        ])
        self.widget.add_class("fruitapp")

        self.dataset_picker.observe(lambda change: None if self.is_quiet else self.open(change["new"]), names="value")
        self.open_button.on_click(lambda _: self.open(self.path_box.value))
        self.run_button.on_click(lambda _: self.start_run())
        self.cancel_button.on_click(lambda _: self.controller.cancel())
        self.export_button.on_click(lambda _: self.export())
        self.tree_picker.observe(lambda change: self.select_tree(change["new"]), names="value")
        self.tabs.observe(lambda change: self._tab_picked(), names="selected_index")
        self._stale: set[int] = set()  # lazy tabs changed while hidden
        if datasets:  # the dataset of the last visit (a reload comes back to it), else the first
            self.open(str(self.controller.last_dataset() or datasets[0]))
        else:
            self.message.value = (f"<p>No dataset found under {html.escape(', '.join(map(str, self.controller.roots)))}. "
                                  "Type a folder path above, or start with <code>fruitapp app --data-root DIR</code>.</p>")

    # -- actions ------------------------------------------------------------------------------------

    def open(self, path: str | None) -> None:
        self.controller.open(path)

    def start_run(self, wait: bool = False) -> None:
        """Count the open dataset in the background (``wait`` for tests)."""
        if self.controller.running or self.controller.dataset is None:
            return
        if self.label_tab.tuning:
            self.on_error("A fine-tune is running; the count starts by itself when it ends (or cancel it).")
            return
        self.run_button.disabled, self.cancel_button.disabled = True, False
        self.progress.start()
        self.controller.start_run(self.workers.value, wait=wait, speed=self.speed_picker.speed)

    def cancel(self) -> None:
        self.controller.cancel()

    def recount(self) -> None:
        """Re-count every tree from memory at the widgets' thresholds and redraw every tab."""
        if self.controller.loaded is None or self.is_quiet:
            return
        try:
            self.controller.recount(**self.thresholds.values())
        except FruitappError as exc:
            self.on_error(str(exc))
            return
        self.download.value = ""
        self.refresh()

    def refresh(self, lazy_too: bool = False) -> None:
        """Redraw every tab; a lazy tab (tree view, map) only if shown, else when it is next picked."""
        self.thresholds.show_ages(self.controller.views)
        for i, tab in enumerate(self.tabs_list):
            if tab.lazy and not lazy_too and self.tabs.selected_index != i:
                self._stale.add(i)
            else:
                self._stale.discard(i)
                tab.refresh()

    def _tab_picked(self) -> None:
        i = self.tabs.selected_index
        if i in self._stale:
            self._stale.discard(i)
            self.tabs_list[i].refresh()
        if i is not None:
            self.tabs_list[i].picked()
            if not self.is_quiet:
                self.controller.remember(tab=self.tabs_list[i].title)

    def show_tree(self, tree: str) -> None:
        """A bar clicked: that tree in the tree view."""
        self.tree_picker.value = tree
        self.tabs.selected_index = self.tabs_list.index(self.tree_tab)

    def show_track(self, track_id: int) -> None:
        """A fruit clicked in the 3D map: its best view in the tree view, marked."""
        self.tabs.selected_index = self.tabs_list.index(self.tree_tab)
        self.tree_tab.show_track(track_id)

    def select_tree(self, tree: str | None) -> None:
        if not tree or self.controller.dataset is None:
            return
        self.selected_tree = tree
        if not self.is_quiet:
            self.controller.remember(tree=tree)
        self.dataset_tab.tree_changed(tree)
        self.tree_tab.tree_changed(tree)
        if self.controller.loaded is not None:
            for tab in (self.tree_tab, self.map_tab):
                i = self.tabs_list.index(tab)
                if self.tabs.selected_index == i:
                    tab.refresh()
                else:
                    self._stale.add(i)

    def export(self) -> None:
        """counts.csv and report.html into the run folder, with the thresholds now set; and download links."""
        try:
            exported = self.controller.export()
        except FruitappError as exc:
            self.on_error(str(exc))
            return
        if exported is None:
            return
        self.download.value = download_links_html(exported)

    def _show_open(self, root: Path) -> None:
        """The picker and the path box say which dataset is open, however it was opened."""
        with self.quiet():
            self.dataset_picker.options = _picker_options(tuple(self.dataset_picker.options), root,
                                                          _label(self.controller.roots, root))
            self.dataset_picker.value = str(root)
            self.path_box.value = ""

    # -- Listener: what the controller says ---------------------------------------------------------

    def on_error(self, text: str) -> None:
        text = printable(text)  # a bidi override or a NUL from a crafted name shows as an escape
        self.message.value = f"<p class='bad' style='color:#b00'>{html.escape(text)}</p>"

    def on_status(self, text: str) -> None:
        text = printable(text)
        if text.startswith("Not counted yet"):
            self.status.value = f"<i>{html.escape(text)}</i>"
        elif text.startswith(("Cancelled.", "Stopped by an error")):
            head, _, rest = text.partition(".")
            self.status.value = f"<b>{html.escape(head)}.</b>{html.escape(rest)}"
        else:
            self.status.value = html.escape(text)

    def on_progress(self, event: ProgressEvent) -> None:
        self.progress.update(event)

    def on_opened(self, dataset: Dataset, rows) -> None:
        self._show_open(dataset.root)
        self.message.value = (f"<p>{html.escape(printable(dataset.root))}: {len(rows)} trees, "
                              f"{sum(r.frames for r in rows)} frames, ground truth for {len(dataset.ground_truth)}.</p>")
        trouble = problems(rows)
        if trouble:  # said once, where the user looks; nothing to count leaves Count fruit off
            self.message.value += f"<p class='bad' style='color:#b00'>{html.escape(printable(trouble))}</p>"
        self.dataset_tab.table.value = rows_html(rows)
        for tab in self.tabs_list:  # nothing of the dataset open before stays on screen
            tab.clear()
        self.thresholds.show(self.controller.correct)
        self.thresholds.show_ages({})
        self.speed_picker.show(DEFAULT_SPEED)
        self.progress.reset()
        with self.quiet():
            self.tree_picker.options = dataset.trees
            self.tree_picker.value = dataset.trees[0]
        self.select_tree(dataset.trees[0])
        self.run_button.disabled = all(r.problem for r in rows)
        self.export_button.disabled = True
        self.fit_panel.enable(False)
        self.download.value = ""
        self.tabs.selected_index = self.tabs_list.index(self.dataset_tab)  # nothing counted: show what is there

    def on_loaded(self, note: str) -> None:
        loaded = self.controller.loaded
        self.thresholds.show(self.controller.correct)
        self.speed_picker.show(speed_of(loaded.config))
        self.progress.done(len(loaded.trees))
        self.export_button.disabled = False
        self.fit_panel.enable(True, sum(n is not None for n in loaded.info.ground_truth.values()))
        for tab in self.tabs_list:
            tab.loaded()
        page = self.controller.page  # the tree and tab this run was left at, where there are
        titles = [t.title for t in self.tabs_list]
        with self.quiet():
            if page.get("tree") in self.tree_picker.options:
                self.tree_picker.value = page["tree"]
            # a count ends on its table; a run opened again on the tab it was left at
            reopened = note.startswith("Opened") and page.get("tab") in titles
            self.tabs.selected_index = titles.index(page["tab"]) if reopened else self.tabs_list.index(self.counts_tab)
        shown = html.escape(printable(loaded.run.path))
        self.status.value = f"<b>{html.escape(note)}</b> Run folder: <code>{shown}</code>"
        self.select_tree(self.tree_picker.value)
        self.refresh()
        self._tab_picked()  # a tab shown again by the quiet switch above draws itself

    def on_run_finished(self) -> None:
        self.run_button.disabled, self.cancel_button.disabled = False, True
        self.progress.finished()


def _picker_options(options: tuple, root: Path, label: str) -> tuple:
    """The dataset picker's options with ``root`` among them (a folder typed in the path box joins the list)."""
    values = [str(value) for _, value in options]
    return options if str(root) in values else (*options, (label, str(root)))


def _label(roots: list[Path], path: Path) -> str:
    """A dataset as the picker lists it: its path under its data root."""
    for root in roots:
        if root in path.parents:
            return str(path.relative_to(root))
    return path.name


def build_dashboard(roots: list[Path] | None = None):
    """The dashboard's root widget (display it, or let Voila render it)."""
    return Dashboard(roots).widget


def download_links_html(exported) -> str:
    """Where the report was saved, and links that download its files under their own names (the
    trees' GeoJSON among them where their positions are known in degrees)."""
    links = []
    from ..views.exports import WRITERS  # lazy: plotly is slow to import

    files = [(exported.counts, WRITERS["csv"].mime), (exported.report, WRITERS["report"].mime),
             (exported.spreadsheet, WRITERS["xlsx"].mime)]
    if exported.trees_map is not None:
        files.append((exported.trees_map, WRITERS["geojson"].mime))
    for path, kind in files:
        data = base64.b64encode(path.read_bytes()).decode()
        size = f"{path.stat().st_size / 1e6:.1f} MB" if path.stat().st_size > 1e5 else f"{path.stat().st_size / 1e3:.0f} kB"
        links.append(f"<a download='{html.escape(path.name)}' href='data:{kind};base64,{data}'>"
                     f"{html.escape(path.name)}</a> ({size})")
    note = f"<br><span class='muted'>{html.escape(exported.map_note)}</span>" if exported.map_note else ""
    return (f"<p>Saved to <code>{html.escape(str(exported.report.parent))}</code>:<br>"
            + " &middot; ".join(links) + note + "</p>")
