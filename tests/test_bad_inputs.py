"""Bad input, end to end through `fruitapp count`: a clear message naming the culprit (exit 2), or a
warning and a skip, and never a half-written run. (Parser-level cases: test_io, test_labels, test_infer.)"""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
from conftest import write_dataset, write_sequence

from fruitapp.cli import main


def _count(dataset, run, model, *extra) -> int:
    return main(["count", str(dataset), "--out", str(run), "-q", "--model", str(model), *extra])


def test_a_corrupt_jpeg_mid_sequence_is_skipped_and_listed(tmp_path, tiny_model):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 5})
    frames = root / "t1" / "frames"
    bad = sorted(frames.iterdir())[2]
    bad.write_bytes(b"\xff\xd8\xff\xe0 this is not really a JPEG")
    assert _count(root, tmp_path / "run", tiny_model) == 0
    counts = (tmp_path / "run" / "counts.csv").read_text()
    assert f"skipped 1 unreadable frame(s): {bad.name}" in counts
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert bad.name in summary["notes"]["t1"]


def test_a_video_cut_short_mid_stream_is_counted_with_a_note(tmp_path, tiny_model):
    from conftest import write_video

    video = write_video(tmp_path / "orchard" / "t1.avi", frames=20)
    video.write_bytes(video.read_bytes()[: video.stat().st_size * 6 // 10])  # a copy interrupted
    assert _count(video, tmp_path / "run", tiny_model) == 0
    counts = (tmp_path / "run" / "counts.csv").read_text()
    assert "unreadable frame(s): frame_0000" in counts, counts
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert "unreadable frame(s)" in summary["notes"]["t1"]


def test_frames_of_mixed_sizes_are_refused_by_name(tmp_path, tiny_model, capsys):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 4})
    odd = sorted((root / "t1" / "frames").iterdir())[3]
    cv2.imwrite(str(odd), np.zeros((60, 80, 3), np.uint8))
    assert _count(root, tmp_path / "run", tiny_model) == 2
    err = capsys.readouterr().err
    assert odd.name in err and "80x60" in err and "one size" in err
    assert not (tmp_path / "run" / "counts.csv").exists()


def test_a_one_frame_sequence_counts_without_a_3d_model(tmp_path, tiny_model):
    root = write_dataset(tmp_path / "orchard", trees={"single": 1})
    assert _count(root, tmp_path / "run", tiny_model) == 0
    row = (tmp_path / "run" / "counts.csv").read_text().splitlines()[1]
    assert row.startswith("single,") and "only 1 frames" in row and "not corrected" in row


def test_a_sequence_without_fruit_counts_zero(tmp_path):
    seq = tmp_path / "orchard" / "bare"
    (seq / "frames").mkdir(parents=True)
    for k in range(4):  # plain grey frames: nothing fruit-like
        cv2.imwrite(str(seq / "frames" / f"{k}.png"), np.full((48, 64, 3), 120, np.uint8))
    assert main(["count", str(tmp_path / "orchard"), "--out", str(tmp_path / "run"), "-q"]) == 0  # shipped model
    row = (tmp_path / "run" / "counts.csv").read_text().splitlines()[1].split(",")
    assert row[:3] == ["bare", "0", "0"]


def test_black_frames_make_sfm_fail_cleanly(tmp_path, tiny_model):
    seq = tmp_path / "orchard" / "night"
    (seq / "frames").mkdir(parents=True)
    for k in range(5):
        cv2.imwrite(str(seq / "frames" / f"{k}.png"), np.zeros((48, 64, 3), np.uint8))
    assert _count(tmp_path / "orchard", tmp_path / "run", tiny_model) == 0
    assert ",failed," in (tmp_path / "run" / "counts.csv").read_text()


def test_every_fruit_rejected_gives_zero_and_says_why(counted_orchard, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(counted_orchard, run)
    assert main(["recount", str(run), "--size-min", "7.9", "--size-max", "8", "-q"]) == 0
    for line in (run / "counts.csv").read_text().splitlines()[1:]:
        tree, uncorrected, corrected, truth, error, small, *_ = line.split(",")
        # only fruit that could not be placed in 3D survive (nothing rejects them), and the note says so
        assert int(small) > 0
        assert corrected == "0" or f"{corrected} counted fruit could not be placed in 3D" in line


def test_a_model_file_that_is_not_ours_is_named(tmp_path, capsys):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 2})
    fake = tmp_path / "weights.pt"
    fake.write_bytes(b"not a model at all")
    assert main(["count", str(root), "--out", str(tmp_path / "run"), "-q", "--model", str(fake)]) == 2
    assert "weights.pt" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # nothing written: no config.json, run.json or trees/


@pytest.mark.parametrize("name", ["tree with spaces", "äpfel-baum ñ"])
def test_spaces_and_non_ascii_in_paths(tmp_path, tiny_model, name):
    root = tmp_path / "my orchard"
    write_sequence(root / name, frames=3)
    assert _count(root, tmp_path / "run ü", tiny_model) == 0
    assert (tmp_path / "run ü" / "counts.csv").read_text().splitlines()[1].startswith(name + ",")


def test_an_empty_dataset_and_a_folder_of_non_images(tmp_path, tiny_model, capsys):
    (tmp_path / "empty").mkdir()
    assert _count(tmp_path / "empty", tmp_path / "run1", tiny_model) == 2
    assert "empty" in capsys.readouterr().err
    junk = tmp_path / "junk" / "t1" / "frames"
    junk.mkdir(parents=True)
    (junk / "notes.txt").write_text("hello")
    assert _count(tmp_path / "junk", tmp_path / "run2", tiny_model) == 2
    assert "no images" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--frame-step", "0"], "input.frame_step: must be >= 1, got 0"),
    (["--workers", "0"], "--workers must be >= 1, got 0"),
])
def test_zero_steps_and_workers_are_refused_not_ignored(tmp_path, tiny_model, capsys, extra, message):
    root = write_dataset(tmp_path / "orchard", trees={"a": 3})
    assert _count(root, tmp_path / "run", tiny_model, *extra) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run" / "counts.csv").exists()


def test_a_ground_truth_beyond_any_tree_is_refused_before_anything_is_written(tmp_path, tiny_model, capsys):
    root = write_dataset(tmp_path / "orchard", trees={"a": 3})
    (root / "ground_truth.csv").write_text("tree,count\na," + "9" * 400 + "\n")
    assert _count(root, tmp_path / "run", tiny_model) == 2
    err = capsys.readouterr().err
    assert "ground_truth.csv, line 2: count of tree 'a' is 999999" in err and "not a count" in err and len(err) < 400
    assert not (tmp_path / "run").exists()


def test_frames_a_few_pixels_across_get_a_message(tmp_path, tiny_model, capsys):
    seq = tmp_path / "tiny"
    (seq / "frames").mkdir(parents=True)
    for i in range(4):
        cv2.imwrite(str(seq / "frames" / f"{i}.png"), np.full((4, 6, 3), 50 * i, np.uint8))
    assert _count(seq, tmp_path / "run", tiny_model) == 2
    assert "frames are 6x4 pixels: too small to find fruit in" in capsys.readouterr().err


def test_count_dot_inside_a_sequence_folder_counts_that_tree(tmp_path, tiny_model, monkeypatch):
    seq = write_sequence(tmp_path / "tree7", frames=4)
    monkeypatch.chdir(seq)
    assert _count(".", tmp_path / "run", tiny_model) == 0
    assert (tmp_path / "run" / "counts.csv").read_text().splitlines()[1].startswith("tree7,")


def test_counts_with_absurd_numbers_are_a_named_error(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "counts.csv").write_text("tree,uncorrected,corrected,ground_truth\na,1" + "0" * 30 + ",3,4\n")
    assert main(["evaluate", str(run)]) == 2
    assert "counts.csv, line 2: bad row (a count has more than 12 digits)" in capsys.readouterr().err


def test_a_camera_json_for_other_frames_is_refused_by_name(tmp_path, tiny_model, capsys):
    seq = write_sequence(tmp_path / "tree1", frames=3,
                         camera={"model": "PINHOLE", "width": 1280, "height": 960, "fx": 1500.0, "fy": 1500.0,
                                 "cx": 640.0, "cy": 480.0})
    assert _count(seq, tmp_path / "run", tiny_model) == 2
    assert "camera.json is for 1280x960 images but the frames are 64x48" in capsys.readouterr().err


def test_sfm_scratch_files_live_in_the_run_folder_and_what_a_killed_run_left_is_removed(tmp_path, tiny_model, monkeypatch):
    import tempfile

    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    root = write_dataset(tmp_path / "orchard", trees={"t1": 6})
    left = tmp_path / "run" / "trees" / "t1" / "sfm-work"
    left.mkdir(parents=True)
    (left / "database.db").write_bytes(b"what a killed run left")
    assert _count(root, tmp_path / "run", tiny_model) == 0
    assert not left.exists()
    assert not list((tmp_path / "tmp").glob("fruitapp-*"))


def test_a_frame_beyond_the_pixel_limit_is_refused_before_it_is_decoded(tmp_path, tiny_model, capsys):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    huge = sorted((root / "t1" / "frames").iterdir())[0]
    cv2.imwrite(str(huge.with_suffix(".jpg")), np.zeros((9000, 12000, 3), np.uint8))
    huge.unlink()
    assert _count(root, tmp_path / "run", tiny_model) == 2
    err = capsys.readouterr().err
    assert "12000x9000 (108 MP), above the 40 MP" in err and huge.stem in err
    assert not (tmp_path / "run" / "counts.csv").exists()
