
import dataclasses
import json
import os
import re
import subprocess
import sys

import pytest
from conftest import write_dataset, write_sequence, write_video

from fruitapp.app.browse import data_roots, find_datasets, resolve_inside_roots
from fruitapp.app.dashboard import Dashboard
from fruitapp.core.errors import InputError


def test_paths_outside_the_data_roots_are_refused(tmp_path):
    root = tmp_path / "data"
    (root / "orchard").mkdir(parents=True)
    assert resolve_inside_roots(root / "orchard", [root]) == (root / "orchard").resolve()
    for outside in (tmp_path, root / ".." / "elsewhere", "/etc"):
        with pytest.raises(InputError, match="refused: the dashboard only opens folders under its data roots"):
            resolve_inside_roots(outside, [root.resolve()])


def test_symlink_out_of_the_root_is_refused(tmp_path):
    root = tmp_path / "data"
    root.mkdir()
    (root / "link").symlink_to(tmp_path)
    with pytest.raises(InputError, match="refused"):
        resolve_inside_roots(root / "link", [root.resolve()])


def test_data_roots_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("FRUITAPP_DATA_ROOTS", f"{tmp_path / 'a'}:{tmp_path / 'b'}")
    assert data_roots() == [(tmp_path / "a").resolve(), (tmp_path / "b").resolve()]
    monkeypatch.delenv("FRUITAPP_DATA_ROOTS")
    assert data_roots()[0].name == "data_samples"


def test_find_datasets_finds_datasets_and_lone_sequences(tmp_path):
    write_dataset(tmp_path / "day", trees={"t1": 2})
    write_sequence(tmp_path / "more" / "single", frames=2)
    write_video(tmp_path / "videos" / "row1" / "clip.avi", frames=2)
    (tmp_path / "empty").mkdir()
    found = [p.relative_to(tmp_path).as_posix() for p in find_datasets([tmp_path])]
    assert found == ["day", "more", "videos"]


def test_dashboard_opens_a_dataset_and_previews_its_first_tree(tmp_path):
    write_dataset(tmp_path / "orchard", trees={"t1": 3, "t2": 2}, truth={"t1": 5})
    board = Dashboard(roots=[tmp_path.resolve()])
    assert board.controller.dataset is not None and board.controller.dataset.trees == ["t1", "t2"]
    assert "2 trees, 5 frames, ground truth for 1" in board.message.value
    assert "<td>t1</td><td>3</td><td>frames/</td>" in board.dataset_tab.table.value
    assert board.dataset_tab.preview.value[:2] == b"\xff\xd8"  # a JPEG
    board.tree_picker.value = "t2"
    assert board.dataset_tab.preview.value[:2] == b"\xff\xd8"


def test_a_folder_of_files_that_are_no_images_says_so_once_and_cannot_be_counted(tmp_path):
    write_dataset(tmp_path / "orchard", trees={"t1": 2})
    frames = tmp_path / "junk" / "tree" / "frames"
    frames.mkdir(parents=True)
    for name in ("a.jpg", "b.png"):
        (frames / name).write_text("not an image")
    (frames / "notes.txt").write_text("hello")
    board = Dashboard(roots=[tmp_path.resolve()])
    board.open(str(tmp_path / "orchard"))
    assert board.dataset_tab.preview.value[:2] == b"\xff\xd8" and not board.run_button.disabled
    board.open(str(tmp_path / "junk"))
    assert board.controller.dataset.trees == ["tree"]
    assert board.message.value.count("no frame of it can be read as an image") == 1
    assert "Nothing here can be counted" in board.message.value
    assert "<th>problem</th>" in board.dataset_tab.table.value
    # the orchard's frame is not shown as this one's, and Count fruit is off
    assert board.dataset_tab.preview.value == b"" and board.dataset_tab.preview.layout.display == "none"
    assert board.run_button.disabled
    board.open(str(tmp_path / "orchard"))
    assert not board.run_button.disabled and board.dataset_tab.preview.layout.display is None
    assert "problem" not in board.dataset_tab.table.value


def test_dashboard_refuses_outside_paths_and_keeps_the_open_dataset(tmp_path):
    write_dataset(tmp_path / "data" / "orchard", trees={"t1": 2})
    write_dataset(tmp_path / "secret", trees={"s": 2})
    board = Dashboard(roots=[(tmp_path / "data").resolve()])
    board.path_box.value = str(tmp_path / "secret")
    board.open_button.click()
    assert "refused" in board.message.value
    assert board.controller.dataset.trees == ["t1"]


def test_dashboard_without_datasets_says_what_to_do(tmp_path):
    board = Dashboard(roots=[tmp_path.resolve()])
    assert board.controller.dataset is None and "No dataset found" in board.message.value


def test_bad_folder_message_names_it(tmp_path):
    (tmp_path / "junk").mkdir()
    board = Dashboard(roots=[tmp_path.resolve()])
    board.open(str(tmp_path / "junk"))
    assert "no sequences found" in board.message.value and "junk" in board.message.value


def _board_on(tmp_path, rendered_orchard, counted_orchard, show_map=False):
    import shutil

    from fruitapp.run.session import run_dir_for

    data = tmp_path / "data"
    shutil.copytree(rendered_orchard, data / "orchard")
    runs = tmp_path / "runs"
    shutil.copytree(counted_orchard, run_dir_for(data / "orchard", runs))
    # the copied run points at the original dataset; point it at the copy
    info_path = run_dir_for(data / "orchard", runs) / "run.json"
    info = json.loads(info_path.read_text())
    info["dataset"] = str((data / "orchard").resolve())
    info_path.write_text(json.dumps(info))
    return Dashboard(roots=[data.resolve()], runs_dir=runs, show_map=show_map)


def test_a_counted_dataset_reopens_from_its_cache_and_thresholds_recount(tmp_path, rendered_orchard, counted_orchard):
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    assert "Opened the saved counts" in board.status.value
    assert board.controller.loaded is not None and set(board.controller.views) == {"tree_01", "tree_02"}
    assert "Count / ground truth" in board.counts_tab.summary.value
    assert [list(t.y) for t in board.counts_tab.counts_chart.data][0] == [v.result.uncorrected for v in board.controller.views.values()]
    before = sum(v.result.corrected for v in board.controller.views.values())
    board.thresholds.size_range.value = (2.5, 4.0)            # most fruit are now "too small"
    after = sum(v.result.corrected for v in board.controller.views.values())
    assert after < before
    assert list(board.size_tab.size_chart.layout.shapes)[0].x0 == 2.5
    ages = sorted({v.min_age for v in board.controller.views.values()})
    assert board.thresholds.track_age.value == ages[0] and f"in use: {ages[0]}" in board.thresholds.auto_age_in_use.value
    board.thresholds.auto_age.value = False                   # the slider starts from the auto value in use
    assert not board.thresholds.track_age.disabled
    board.thresholds.track_age.value = 2
    assert all(v.min_age == 2 for v in board.controller.views.values())
    assert board.tree_tab.tree_view.value == b""            # the tree view is drawn when it is looked at
    board.tabs.selected_index = board.tabs_list.index(board.tree_tab)
    assert board.tree_tab.tree_view.value[:2] == b"\xff\xd8" and "counted" in board.tree_tab.tree_caption.value


def test_a_page_opens_saved_counts_without_loading_torch_or_colmap(tmp_path, rendered_orchard, counted_orchard):
    """Every page load starts a kernel: what it imports before a count is the wait a user sees on
    each visit and reload. torch and pycolmap load with the first count; jsonschema's slow IRI
    parser (rfc3987-syntax, pulled in through plotly's widgets) never loads."""
    _board_on(tmp_path, rendered_orchard, counted_orchard)   # the saved run, where a page finds it
    script = ("import sys; from pathlib import Path; from fruitapp.app.dashboard import Dashboard\n"
              f"board = Dashboard([Path({str(tmp_path / 'data')!r})])\n"
              "assert 'Opened the saved counts' in board.status.value, board.status.value\n"
              "print(sorted(m for m in ('torch', 'pycolmap', 'rfc3987_syntax') if m in sys.modules))")
    env = {**os.environ, "FRUITAPP_RUNS_DIR": str(tmp_path / "runs")}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[]", done.stdout


def test_the_tree_view_shows_every_fate_with_the_table_numbers(tmp_path, rendered_orchard, counted_orchard):
    from fruitapp.core.types import Fate

    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    board.thresholds.size_range.value = (0.8, 1.6)            # rejects fruit on both sides
    board.tabs.selected_index = board.tabs_list.index(board.tree_tab)
    tab, view = board.tree_tab, board.controller.views[board.selected_tree]
    boxes = {fate: box.description for fate, box in tab.fate_boxes.items()}
    assert boxes[Fate.COUNTED] == f"counted ({view.result.corrected})"
    assert boxes[Fate.TOO_SMALL] == f"too small ({view.result.rejected['size_small']})"
    assert boxes[Fate.TOO_LARGE] == f"too large ({view.result.rejected['size_large']})"
    assert view.result.rejected["size_small"] and view.result.rejected["size_large"]
    crops = tab.grid.value.count("class='fruitapp-crop'")
    assert crops == view.result.uncorrected and "counted: " in tab.grid.value  # short tracks hidden at first
    everything = tab.tree_view.value
    tab.fate_boxes[Fate.COUNTED].value = False     # filter: only the rejected fruit
    assert tab.tree_view.value != everything and "counted: " not in tab.grid.value
    assert tab.grid.value.count("class='fruitapp-crop'") == view.result.uncorrected - view.result.corrected
    tab.fate_boxes[Fate.TOO_SHORT].value = True
    assert "too short to count: " in tab.grid.value
    # the tracks merged into a fruit: hidden at first, one tick away, as many as the table's column
    assert view.result.rejected["merged"] > 0 and "merged: " not in tab.grid.value
    tab.fate_boxes[Fate.MERGED].value = True
    assert "merged: " in tab.grid.value and boxes[Fate.MERGED] == f"merged ({view.result.rejected['merged']})"
    # a fruit picked in the 3D map: its best view, marked, named in the caption
    fates = board.controller.fates(board.selected_tree)
    track_id = next(f.track_id for f in fates.values() if f.fate is Fate.TOO_SMALL)
    board.show_track(track_id)
    assert board.tabs.selected_index == board.tabs_list.index(tab)
    assert f"fruit #{track_id}: too small" in tab.tree_caption.value
    best = min(f.first_frame for f in fates.values() if f.track_id == track_id)
    assert tab.tree_frame.value - 1 >= best


def test_the_per_tree_table_sorts_and_totals(tmp_path, rendered_orchard, counted_orchard):
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    table = board.counts_tab.trees_table.value
    total = sum(v.result.corrected for v in board.controller.views.values())
    assert "all 2 trees" in table and f"<th><b>{total}</b></th>" in table
    assert "too small" in table and "track age" in table and "error" in table
    board.counts_tab.sort_by.value = "corrected"
    board.counts_tab.descending.value = True
    rows = re.findall(r"<tr><td>(tree_\d+)</td><td>\d+</td><td><b>(\d+)</b>", board.counts_tab.trees_table.value)
    assert [int(n) for _, n in rows] == sorted((v.result.corrected for v in board.controller.views.values()), reverse=True)


def test_fit_needs_three_trees_counted_by_hand_and_says_so(tmp_path, rendered_orchard, counted_orchard):
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    assert board.fit_panel.fit_button.disabled and "needs 3 trees counted by hand" in board.fit_panel.result.value
    before = board.controller.correct
    board.fit_panel.fit(wait=True)
    assert "at least 3 trees with ground truth" in board.fit_panel.result.value
    assert board.controller.correct == before
    board.thresholds.size_range.value = (1.0, 4.0)
    board.fit_panel.reset()
    assert board.thresholds.size_range.value == (0.4, 4.0) and board.controller.correct.size_min == 0.4


def test_export_writes_counts_and_a_self_contained_report(tmp_path, rendered_orchard, counted_orchard):
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    board.thresholds.depth_factor.value = 1.3
    board.export()
    run = board.controller.loaded.run.path
    report = (run / "report.html").read_text()
    assert "Fruit count: orchard" in report and "1.3" in report and "plotly" in report.lower()
    assert "<script src=" not in report  # nothing fetched from the network
    rows = (run / "counts.csv").read_text().splitlines()
    assert rows[0].startswith("tree,uncorrected,corrected") and len(rows) == 3
    assert json.loads((run / "config.json").read_text())["correct"]["depth_factor"] == 1.3
    assert "_report.html'" in board.download.value and "download='orchard_" in board.download.value


def test_run_and_cancel_from_the_dashboard(tmp_path, tiny_model, monkeypatch):
    from fruitapp.core.config import PipelineConfig, SegmentConfig

    write_dataset(tmp_path / "data" / "orchard", trees={"t1": 3, "t2": 3}, truth={"t1": 1})
    monkeypatch.setattr(PipelineConfig, "__init__", _with_model(PipelineConfig.__init__, SegmentConfig, tiny_model))
    board = Dashboard(roots=[(tmp_path / "data").resolve()], runs_dir=tmp_path / "runs", show_map=False)
    assert "Not counted yet" in board.status.value
    assert board.counts_tab.charts.layout.display == "none" and "appear here once" in board.counts_tab.summary.value
    board.cancel()                                  # a cancel before the run starts is forgotten by start_run
    board.start_run(wait=True)
    assert board.controller.loaded is not None and "Counted." in board.status.value
    assert board.counts_tab.charts.layout.display is None and "Count / ground truth" in board.counts_tab.summary.value
    assert board.progress.tree_progress.value == board.progress.tree_progress.max == 2
    assert board.progress.clock_text.value.startswith("the whole count took ") and "building the 3D model" not in board.status.value
    assert board.progress.tree_progress.description == "Trees 2/2"
    # a cancelled run says so and keeps the finished steps
    board2 = Dashboard(roots=[(tmp_path / "data").resolve()], runs_dir=tmp_path / "runs2", show_map=False)
    original = board2.on_progress

    def cancel_soon(event):
        if event.task == "tracks":
            board2.cancel()                         # as the Cancel button does, mid-run
        original(event)

    board2.on_progress = cancel_soon
    board2.start_run(wait=True)
    assert "Cancelled" in board2.status.value and not board2.run_button.disabled


def _with_model(init, segment_cls, model):
    def patched(self, *args, **kwargs):
        init(self, *args, **kwargs)
        if self.segment.model is None:
            object.__setattr__(self, "segment", segment_cls(model=str(model), threads=1))
    return patched


@pytest.mark.slow
def test_a_parallel_run_from_the_dashboard(tmp_path, tiny_model, monkeypatch):
    from fruitapp.core.config import PipelineConfig, SegmentConfig

    write_dataset(tmp_path / "data" / "orchard", trees={"t1": 3, "t2": 3, "t3": 3})
    monkeypatch.setattr(PipelineConfig, "__init__", _with_model(PipelineConfig.__init__, SegmentConfig, tiny_model))
    board = Dashboard(roots=[(tmp_path / "data").resolve()], runs_dir=tmp_path / "runs", show_map=False)
    board.workers.value = 2
    board.start_run(wait=True)
    assert "Counted." in board.status.value, board.message.value
    assert set(board.controller.views) == {"t1", "t2", "t3"} and board.progress.tree_progress.value == 3


def test_switching_dataset_leaves_nothing_of_the_old_one_on_screen(tmp_path, rendered_orchard, counted_orchard):
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    board.thresholds.size_range.value = (1.0, 4.0)
    assert "Count / ground truth" in board.counts_tab.summary.value and board.size_tab.size_chart.data
    board.tree_tab.refresh()
    assert any("(" in box.description for box in board.tree_tab.fate_boxes.values())
    assert board.tree_tab.tree_frame.max > 1 and board.thresholds.track_age.value != 6
    assert "Counted" in board.counts_tab.provenance.value
    write_dataset(tmp_path / "data" / "other", trees={"x1": 3})
    board.open(str(tmp_path / "data" / "other"))
    assert "Not counted yet" in board.status.value and board.controller.views == {}
    assert board.progress.tree_progress.description == "Trees" and board.progress.tree_progress.value == 0
    assert "appear here once" in board.counts_tab.summary.value and board.counts_tab.charts.layout.display == "none"
    assert not board.counts_tab.counts_chart.data and not board.size_tab.size_chart.data and board.tree_tab.tree_view.value == b""
    assert board.thresholds.size_range.value == (0.4, 4.0) and board.thresholds.auto_age.value  # the new dataset's thresholds
    # the Tree view: no old legend numbers, frame or broken image, the player at one frame; no old age
    assert all("(" not in box.description for box in board.tree_tab.fate_boxes.values())
    assert board.tree_tab.tree_view.layout.display == "none" and board.tree_tab.legend.layout.display == "none"
    assert board.tree_tab.tree_frame.max == 1 and "appears here once" in board.tree_tab.tree_caption.value
    assert board.thresholds.track_age.value == 6 and "when it is counted" in board.thresholds.auto_age_in_use.value
    assert board.counts_tab.provenance.value == ""


def test_the_picker_and_the_path_box_say_which_dataset_is_open(tmp_path):
    root = (tmp_path / "data").resolve()
    write_dataset(root / "a", trees={"t1": 2})
    write_dataset(root / "b", trees={"u1": 2})
    board = Dashboard(roots=[root])
    assert board.dataset_picker.value == str(root / "a")
    write_dataset(root / "deep" / "c", trees={"v1": 2})   # under a root, but not listed
    board.path_box.value = str(root / "deep" / "c")
    board.open_button.click()
    assert board.controller.dataset.root == root / "deep" / "c" and board.dataset_picker.value == str(root / "deep" / "c")
    assert board.path_box.value == "" and ("deep/c", str(root / "deep" / "c")) in board.dataset_picker.options
    board.dataset_picker.value = str(root / "b")
    assert board.controller.dataset.trees == ["u1"] and board.dataset_picker.value == str(root / "b")


def test_the_counting_speed_is_used_kept_and_shown_again(tmp_path, tiny_model, monkeypatch):
    from fruitapp.app.panels import OWN_SETTINGS
    from fruitapp.core.config import PRESETS, PipelineConfig, SegmentConfig
    from fruitapp.run.runfolder import RunFolder

    write_dataset(tmp_path / "data" / "orchard", trees={"t1": 4, "t2": 4, "t3": 4})
    monkeypatch.setattr(PipelineConfig, "__init__", _with_model(PipelineConfig.__init__, SegmentConfig, tiny_model))
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")  # as `fruitapp app` starts the kernels: the count overlaps
    roots, runs = [(tmp_path / "data").resolve()], tmp_path / "runs"
    board = Dashboard(roots=roots, runs_dir=runs, show_map=False)
    assert board.speed.value == "accurate" and "every frame" in board.speed_help.value
    board.speed.value = "realtime"
    assert "keyframes" in board.speed_help.value
    board.start_run(wait=True)
    assert "Counted." in board.status.value, board.message.value
    assert set(board.controller.views) == {"t1", "t2", "t3"} and board.progress.tree_progress.value == 3
    config = RunFolder(board.controller.run_path).read_config()
    assert config.sfm == PRESETS["realtime"].sfm and config.segment.precision == "fastest"
    # reopened, the page shows the speed the counts were made at
    again = Dashboard(roots=roots, runs_dir=runs, show_map=False)
    assert again.controller.loaded is not None and again.speed.value == "realtime"
    # a run folder with settings of its own keeps them, and says so
    RunFolder(board.controller.run_path).write_config(dataclasses.replace(
        config, sfm=dataclasses.replace(config.sfm, keyframe_parallax=0.02)))
    own = Dashboard(roots=roots, runs_dir=runs, show_map=False)
    assert own.speed.value == OWN_SETTINGS and "settings of its own" in own.speed_help.value
    own.start_run(wait=True)
    assert RunFolder(board.controller.run_path).read_config().sfm.keyframe_parallax == 0.02


def test_the_progress_line_shows_a_tree_behind_the_one_in_front():
    import ipywidgets as w

    from fruitapp.app.panels import ProgressPanel
    from fruitapp.core.progress import ProgressEvent

    status = w.HTML()
    panel = ProgressPanel(status, lambda: False)
    panel.update(ProgressEvent("detections", 60, 60, tree="t1"))
    panel.update(ProgressEvent("sfm", 0, 3, tree="t1", message="features"))
    assert status.value.startswith("t1: building the 3D model, features") and panel.stage_progress.max == 3
    panel.update(ProgressEvent("detections", 10, 60, tree="t2"))  # t2 in front, t1's SfM behind it
    panel.update(ProgressEvent("sfm", 1, 3, tree="t1", message="matching"))
    assert status.value == ("t2: finding fruit (10 of 60 frames) &middot; "
                            "t1: building the 3D model, matching (1 of 3 steps)")
    assert (panel.stage_progress.value, panel.stage_progress.max) == (10, 60)  # the bar stays with t2
    panel.update(ProgressEvent("detections", 0, 60, tree="t3"))   # t1 done, t2's SfM not begun
    assert status.value == "t3: finding fruit (0 of 60 frames)"
    panel.reset()
    panel.done(3)  # a counted run opened again (a reload): both bars full
    assert (panel.tree_progress.value, panel.stage_progress.value) == (3, panel.stage_progress.max) != (3, 0)


def test_the_table_order_button_and_the_frame_steps_say_and_do_what_they_show(tmp_path, rendered_orchard, counted_orchard):
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    counts = board.counts_tab
    assert counts.descending.description == "smallest first"
    counts.sort_by.value = "corrected"
    counts.descending.value = True
    assert counts.descending.description == "largest first"
    assert "Sorted by this column, largest first" in counts.trees_table.value
    tab = board.tree_tab
    tab.refresh()
    start = tab.tree_frame.value
    tab.forward.click()
    assert tab.tree_frame.value == start + 1
    tab.back.click()
    tab.back.click()
    assert tab.tree_frame.value == start - 1
    tab.tree_frame.value = 1
    tab.back.click()
    assert tab.tree_frame.value == 1  # never before the first frame


def test_every_duplicate_rule_is_in_the_rules_panel(tmp_path, rendered_orchard, counted_orchard):
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    rules = board.thresholds
    rules.merge_tracks.value = False  # the paper's count of tracks: the duplicate rules alone decide
    before = sum(v.result.rejected.get("duplicate", 0) for v in board.controller.views.values())
    rules.duplicate_distance.value = 0.0
    rules.duplicate_reprojection.value = 0.0
    assert board.controller.correct.duplicate_reprojection == 0.0
    assert sum(v.result.rejected.get("duplicate", 0) for v in board.controller.views.values()) == 0 < before
    rows = board.controller.loaded.run.counts_path.read_text().splitlines()
    assert "rule_duplicate_reprojection" in rows[0]


def test_the_3d_maps_legend_agrees_with_the_table_and_says_what_it_cannot_place(tmp_path, rendered_orchard,
                                                                                counted_orchard):
    """The map draws only the fruit SfM placed; its legend adds the others, so each fate's number is
    the table's and the tree view's ("75 counted (and 4 not placed in 3D)" beside a table's 79)."""
    from fruitapp.views.map3d import FruitMap

    board = _board_on(tmp_path, rendered_orchard, counted_orchard, show_map=True)
    try:
        board.tabs.selected_index = board.tabs_list.index(board.map_tab)
        caption = re.sub(r"<[^>]+>", "", board.map_tab.map_caption.value)
        tree = board.tree_picker.value
        result = board.controller.views[tree].result
        expected = {"counted": result.corrected, **{w: result.rejected.get(k, 0) for k, w in
                                                    (("size_small", "too small"), ("depth", "row behind"),
                                                     ("merged", "merged"))}}
        assert "not placed in 3D" in caption, caption  # the rendered trees have fruit SfM cannot place
        for words, number in expected.items():
            found = re.search(rf"(\d+) {words}(?: \(and (\d+) not placed in 3D\))?", caption)
            assert found, (words, caption)
            assert int(found.group(1)) + int(found.group(2) or 0) == number, (words, caption, number)
    finally:
        if FruitMap._shared is not None:
            FruitMap._shared.stop()
            FruitMap._shared = None
