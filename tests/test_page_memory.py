"""The page keeps what the grower set: each run's rules, yield settings, tree and tab (page.json in the
run folder), and the dataset opened last, across a reload and a switch to another orchard and back."""

from __future__ import annotations

import dataclasses
import json

from fruitapp.app.controller import Controller
from fruitapp.core.config import CorrectConfig
from tests.conftest import write_dataset
from tests.test_controller import Recorder, _counted


def _reload(controller: Controller) -> tuple[Controller, Recorder]:
    """A new page of the same server: a new controller over the same roots and runs folder."""
    recorder = Recorder()
    again = Controller(controller.roots, controller.runs_dir, listener=recorder)
    assert again.open(again.last_dataset())
    return again, recorder


def test_tuned_rules_tree_and_tab_survive_a_reload(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    counts = controller.loaded.run.counts_path.read_bytes()
    tuned = controller.recount(size_min=0.55, depth_factor=1.3, track_age=4)
    controller.set_harvest(fruit_diameter_mm=71.0)
    controller.remember(tree="tree_02", tab="Tree view")
    again, recorder = _reload(controller)
    assert again.dataset.root == controller.dataset.root  # the orchard last used, not the first one
    assert again.correct == dataclasses.replace(CorrectConfig(), size_min=0.55, depth_factor=1.3, track_age=4)
    assert again.harvest.fruit_diameter_mm == 71.0
    assert {t: v.result.corrected for t, v in again.views.items()} == {t: v.result.corrected for t, v in tuned.items()}
    assert again.page == {"tree": "tree_02", "tab": "Tree view"}
    note = next(text for kind, text in recorder.events if kind == "loaded")
    assert "Rules as you left them on" in note and "Reset to defaults" in note
    assert again.loaded.run.counts_path.read_bytes() == counts  # tuning keeps the page, not the counts


def test_rules_survive_a_switch_to_another_orchard_and_back(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    controller.recount(depth_factor=1.2)
    other = write_dataset(controller.roots[0] / "other", trees={"t1": 2})
    assert controller.open(other) and controller.correct == CorrectConfig()  # a new orchard starts from the defaults
    assert controller.last_dataset() == other.resolve()
    assert controller.open(controller.roots[0] / "orchard")
    assert controller.correct.depth_factor == 1.2


def test_reset_to_defaults_is_kept_too_and_says_nothing_after(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    run_rules = controller.correct
    controller.recount(size_min=0.7)
    controller.recount(**dataclasses.asdict(run_rules))
    again, recorder = _reload(controller)
    assert again.correct == run_rules
    assert "Rules as you left them" not in next(text for kind, text in recorder.events if kind == "loaded")


def test_a_damaged_or_wrong_page_file_is_refused_quietly_and_the_run_s_rules_used(tmp_path, rendered_orchard,
                                                                                  counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    page = controller.loaded.run.path / "page.json"
    for text in ("{not json", json.dumps({"correct": {"size_min": 9.0, "size_max": 1.0}}),
                 json.dumps({"correct": {"no_such_rule": 1}}), json.dumps([1, 2]), json.dumps({"tree": 5})):
        page.write_text(text)
        again, _ = _reload(controller)
        assert again.correct == controller.loaded.config.correct and again.loaded is not None, text
    page.unlink()
    (tmp_path / "elsewhere.json").write_text(json.dumps({"correct": {"size_min": 0.9}}))
    page.symlink_to(tmp_path / "elsewhere.json")  # a page file linked out of the run is not read
    again, _ = _reload(controller)
    assert again.correct == controller.loaded.config.correct


def test_a_last_dataset_outside_the_roots_is_refused_and_the_first_opened(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    (controller.runs_dir / "last_dataset.json").write_text(json.dumps({"dataset": "/etc"}))
    assert controller.last_dataset() is None
    (controller.runs_dir / "last_dataset.json").write_text("{damaged")
    assert controller.last_dataset() is None


def test_a_count_after_tuning_counts_with_the_rules_on_the_page(tmp_path, rendered_orchard, counted_orchard):
    import csv

    controller, recorder = _counted(tmp_path, rendered_orchard, counted_orchard)
    shown = controller.recount(size_min=0.6)
    assert controller.start_run(wait=True)  # the stages are cached: only the count runs
    assert [text for kind, text in recorder.events if kind == "loaded"][-1] == "Counted."  # nothing to say
    rows = list(csv.DictReader(controller.loaded.run.counts_path.open()))
    assert {r["rule_size_min"] for r in rows} == {"0.6"}
    assert [int(r["corrected"]) for r in rows] == [v.result.corrected for v in shown.values()]
