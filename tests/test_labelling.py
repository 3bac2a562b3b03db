"""Labels made in the dashboard: where they go, that `fruitapp train` reads them split by tree, bad
circles and unwritable folders refused whole, the frames suggested, the dataset's model choice, and a
fine-tune that is cancelled writing nothing."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import frame_image, write_dataset, write_video

from fruitapp.adapt.labelstore import (
    choose_model,
    chosen_model,
    circles_dir,
    dataset_models,
    images_dir,
    labelled_frames,
    labelled_items,
    read_frame_labels,
    save_frame_labels,
    with_dataset_model,
)
from fruitapp.adapt.tuning import FineTuneJob, LabelSession, suggest_frames
from fruitapp.app.dashboard import Dashboard
from fruitapp.core.config import PipelineConfig
from fruitapp.core.errors import InputError
from fruitapp.core.types import Detections
from fruitapp.inputs.datasets import open_dataset
from fruitapp.segment.samples import group_of, load_samples, split_by_group


def test_labels_are_saved_beside_the_trees_and_train_reads_them_by_tree(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 4, "t2": 3})
    dataset = open_dataset(root)
    session = LabelSession(dataset)
    session.save("t1", 2, [[10, 20, 5], {"x": 30.5, "y": 24, "r": 4}])
    session.save("t2", 0, [])  # a frame without fruit is a label too
    assert sorted(p.name for p in images_dir(root).iterdir()) == ["t1__frame-00003.png", "t2__frame-00001.png"]
    assert (images_dir(root) / "t1__frame-00003.png").read_bytes() == (root / "t1" / "frames" / "0002.png").read_bytes()
    assert read_frame_labels(root, "t1", 2)[1].x == 30.5 and read_frame_labels(root, "t2", 1) is None
    assert labelled_frames(root) == {"t1": [2], "t2": [0]}
    assert open_dataset(root).trees == ["t1", "t2"]  # labels/ and models/ are not trees
    items = labelled_items(root)
    assert [len(i.labels) for i in items] == [1 * 2, 0] and {group_of(i.image_path) for i in items} == {"t1", "t2"}
    train, held = split_by_group(load_samples(items), 0.2, 0)
    assert len(train) == len(held) == 1 and train[0].group != held[0].group  # split by tree, never by frame


def test_a_video_frame_is_written_as_jpeg(tmp_path):
    write_video(tmp_path / "row" / "clip.avi", frames=4)
    dataset = open_dataset(tmp_path / "row")
    LabelSession(dataset).save("row", 3, [[12, 12, 3]])
    assert [p.suffix for p in images_dir(dataset.root).iterdir()] == [".jpg"]


@pytest.mark.parametrize("circle, why", [([10, 10, 0], "no radius"), ([1e9, 10, 3], "outside the 64x48"),
                                          (["x", 1, 2], "not x, y, r"), ([float("nan"), 1, 2], "outside"),
                                          ([1, 2], "not x, y, r")])
def test_a_bad_circle_is_refused_and_nothing_is_written(tmp_path, circle, why):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 2})
    with pytest.raises(InputError, match=f"circle 2 .*{why}"):
        save_frame_labels(open_dataset(root), "t1", 0, [[5, 5, 2], circle], frame_image(0))
    assert not circles_dir(root).exists() or not any(circles_dir(root).iterdir())


def test_an_unwritable_labels_folder_is_named(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 2})
    (root / "labels").write_text("a file where the folder should be")
    with pytest.raises(InputError, match=r"orchard/labels/images: cannot save labels \(Not a directory\)"):
        save_frame_labels(open_dataset(root), "t1", 0, [[5, 5, 2]], frame_image(0))


def test_an_image_left_without_its_svg_is_not_a_frame_without_fruit(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    LabelSession(open_dataset(root)).save("t1", 0, [[5, 5, 2]])
    shutil.copy(root / "t1" / "frames" / "0001.png", images_dir(root) / "t1__frame-00002.png")  # a crash before its SVG
    assert [i.image_path.name for i in labelled_items(root)] == ["t1__frame-00001.png"]


def test_label_files_carry_the_pages_frame_number_and_older_names_are_still_read(tmp_path):
    """The page's frame 3 is saved as ``__frame-00003``; a label saved by an earlier version under the
    0-based ``__frame00002`` is the same frame: read as such, and renamed (not kept twice) when saved."""
    root = write_dataset(tmp_path / "orchard", trees={"t1": 4})
    images_dir(root).mkdir(parents=True)
    circles_dir(root).mkdir(parents=True)
    shutil.copy(root / "t1" / "frames" / "0002.png", images_dir(root) / "t1__frame00002.png")
    (circles_dir(root) / "t1__frame00002.svg").write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" width="64" height="48"><circle cx="9" cy="9" r="3"/></svg>')
    assert labelled_frames(root) == {"t1": [2]} and read_frame_labels(root, "t1", 2)[0].x == 9
    assert group_of(images_dir(root) / "t1__frame00002.png") == "t1"
    LabelSession(open_dataset(root)).save("t1", 2, [[10, 20, 5]])
    assert sorted(p.name for p in circles_dir(root).iterdir()) == ["t1__frame-00003.svg"]
    assert sorted(p.name for p in images_dir(root).iterdir()) == ["t1__frame-00003.png"]
    assert labelled_frames(root) == {"t1": [2]} and read_frame_labels(root, "t1", 2)[0].x == 10
    assert group_of(images_dir(root) / "t1__frame-00003.png") == "t1"


def _detections(scores) -> Detections:
    n = len(scores)
    boxes = np.array([[i, i, i + 4, i + 4] for i in range(n)], dtype=np.float64).reshape(-1, 4)
    return Detections(boxes=boxes, centers=boxes[:, :2] + 2, areas=np.full(n, 16.0), scores=np.array(scores))


def test_suggestions_spread_over_the_trees_and_start_with_the_unsure_frames():
    from fruitapp.core.types import SequenceDetections

    frames = [_detections([0.95] * 3)] * 20
    frames = frames[:12] + [_detections([0.55, 0.6, 0.65, 0.9])] + frames[13:]  # frame 12: three unsure blobs
    counted = {"a": SequenceDetections(frame_names=tuple(map(str, range(20))), image_size=(64, 48), frames=tuple(frames))}
    picks = suggest_frames({"a": 20, "b": 30}, 6, {"b": [15]}, counted)
    assert picks[0] == ("a", 12)                            # the tree with fewer labels, its most unsure frame
    assert {t for t, _ in picks[:2]} == {"a", "b"}          # then the other tree
    for tree in ("a", "b"):
        chosen = sorted([i for t, i in picks if t == tree] + ([15] if tree == "b" else []))
        assert all(j - i >= 5 for i, j in zip(chosen, chosen[1:])), chosen  # never neighbours
    assert len(picks) == 6 and ("b", 15) not in picks


def test_the_first_suggestion_is_a_frame_of_this_trees_unsure_fruit_not_of_the_row_behind():
    from fruitapp.core.types import SequenceDetections

    def frame(big_scores, small_scores) -> Detections:
        sides = [24.0] * len(big_scores) + [6.0] * len(small_scores)  # the row behind: a quarter of the size
        boxes = np.array([[30 * i, 0, 30 * i + s, s] for i, s in enumerate(sides)], dtype=np.float64)
        return Detections(boxes=boxes, centers=boxes[:, :2] + np.c_[sides, sides] / 2,
                          areas=np.array(sides) ** 2, scores=np.array(big_scores + small_scores))

    frames = [frame([0.95] * 6, [0.95] * 4)] * 20
    frames[3] = frame([0.95] * 6, [0.5] * 12)      # a dozen unsure specks of the row behind
    frames[14] = frame([0.55, 0.6, 0.65, 0.95, 0.95, 0.95], [0.95] * 4)  # three unsure fruit of this tree
    counted = {"a": SequenceDetections(frame_names=tuple(map(str, range(20))), image_size=(640, 48), frames=tuple(frames))}
    assert suggest_frames({"a": 20}, 1, {}, counted) == [("a", 14)]


def test_the_dataset_model_choice_and_what_it_refuses(tmp_path, tiny_model):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 2})
    assert chosen_model(root) is None and with_dataset_model(PipelineConfig(), root) == (PipelineConfig(), "")
    (root / "models").mkdir()
    own = root / "models" / "mine.pt"
    shutil.copy(tiny_model, own)
    choose_model(root, own)
    config, note = with_dataset_model(PipelineConfig(), root)
    assert config.segment.model == str(own.resolve()) and "mine.pt" in note
    assert [m.name for m in dataset_models(root)] == ["mine"]
    choose_model(root, "fast")  # the default's own spelling: a cache counted with the default stays valid
    assert with_dataset_model(PipelineConfig(), root)[0].segment.model is None
    with pytest.raises(InputError, match="must be in"):
        choose_model(root, tiny_model)
    for bad in ({"model": "../../etc/passwd"}, {"model": "gone.pt"}, ["x"]):
        (root / "models" / "chosen.json").write_text(json.dumps(bad))
        with pytest.raises(InputError, match="chosen.json"):
            chosen_model(root)


def test_count_on_the_command_line_uses_the_dataset_model(tmp_path, tiny_model, capsys):
    from fruitapp.cli import main
    from fruitapp.run.runfolder import RunFolder

    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    (root / "models").mkdir()
    shutil.copy(tiny_model, root / "models" / "mine.pt")
    choose_model(root, root / "models" / "mine.pt")
    assert main(["count", str(root), "--out", str(tmp_path / "run"), "-q"]) == 0
    assert RunFolder(tmp_path / "run").read_config().segment.model == str((root / "models" / "mine.pt").resolve())


def test_a_cancelled_fine_tune_writes_no_model(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3, "t2": 3})
    dataset = open_dataset(root)
    for tree in ("t1", "t2"):
        LabelSession(dataset).save(tree, 1, [[11, 24, 5]])
    done = []
    job = FineTuneJob(dataset, "fast", epochs=1, on_done=lambda result, error: done.append((result, error)))
    job.stop.set()  # Cancel pressed before the first step
    job.start().join(120)
    assert done == [(None, "Cancelled: no model was written; the dataset keeps its model.")]
    assert not (root / "models").exists() and chosen_model(root) is None


def test_fine_tune_needs_two_labelled_frames(tmp_path):
    from fruitapp.adapt.tuning import fine_tune_dataset

    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    with pytest.raises(InputError, match="label at least 2 frames first"):
        fine_tune_dataset(open_dataset(root))


def test_the_label_tab_suggests_edits_and_saves_frames(tmp_path):
    root = write_dataset(tmp_path / "data" / "orchard", trees={"t1": 12, "t2": 12})
    board = Dashboard(roots=[(tmp_path / "data").resolve()], show_map=False)
    tab = board.label_tab
    board.tabs.selected_index = board.tabs_list.index(tab)  # picked: frames suggested, the first shown
    assert len(tab.frames) == 6 and {t for t, _ in tab.frames} == {"t1", "t2"}
    assert tab.annotator.natural_width == 64 and tab.annotator.image.startswith("data:image/jpeg;base64,")
    assert "not labelled yet" in tab.frame_status.value and tab.tune.tune_button.disabled
    tab.annotator.circles = [{"x": 20, "y": 24, "r": 5, "state": "label"},
                             {"x": 40, "y": 10, "r": 4, "state": "proposed"}]  # as the page sends an edit
    assert tab.dirty and "changed, not saved yet" in tab.frame_status.value
    first = tab.frames[0]
    tab.step(+1)  # saves the accepted circle only, then shows the next frame
    assert len(read_frame_labels(root, *first)) == 1 and tab.position == 1
    assert "Labelled: <b>1</b> frame of 1 tree" in tab.label_summary.value
    tab.annotator.accept_all()
    tab.step(+1)
    assert "Labelled: <b>2</b> frames of 2 trees" in tab.label_summary.value and not tab.tune.tune_button.disabled
    tab.go(0)  # back to the first: its saved labels, not the model's guesses
    assert [c["state"] for c in tab.annotator.circles] == ["label"] and not tab.dirty
    assert [label for label, _ in tab.tune.model_picker.options][-6:] == [
        "fast: the shipped red-apple model (default)", "accurate: the shipped model with a pretrained encoder",
        "apples: the shipped model for red and green apples",
        "centres: the shipped red-apple model that marks each fruit's centre",
        "apples-centres: the shipped red-and-green model that marks each fruit's centre",
        "accurate-centres: the shipped pretrained-encoder model that marks each fruit's centre"]
