import json
import types

import numpy as np
import pytest
from conftest import CAMERA, write_dataset, write_sequence, write_video

from fruitapp.core.errors import InputError
from fruitapp.inputs.datasets import open_dataset, open_sequence, read_camera, read_ground_truth
from fruitapp.inputs.frames import ImageFolderSource, VideoSource, natural_key


def test_natural_sort_puts_2_before_10():
    names = ["f10.png", "f2.png", "f1.png", "F3.png", "f010b.png"]
    assert sorted(names, key=natural_key) == ["f1.png", "f2.png", "F3.png", "f10.png", "f010b.png"]


def test_image_folder_in_natural_order_with_step(tmp_path):
    names = [f"img{i}.png" for i in (10, 2, 1, 33, 4)]
    write_sequence(tmp_path / "s", names=names)
    (tmp_path / "s" / "frames" / "notes.txt").write_text("not an image")
    source = ImageFolderSource(tmp_path / "s" / "frames")
    assert source.names == ("img1.png", "img2.png", "img4.png", "img10.png", "img33.png")
    stepped = ImageFolderSource(tmp_path / "s" / "frames", step=2)
    assert stepped.names == ("img1.png", "img4.png", "img33.png")
    frames = list(stepped)
    assert [f.index for f in frames] == [0, 1, 2]
    assert frames[0].image.shape == (48, 64, 3) and frames[0].image.dtype == np.uint8


def test_frames_are_streamed_not_preloaded(tmp_path):
    write_sequence(tmp_path / "s", frames=4)
    source = ImageFolderSource(tmp_path / "s" / "frames")
    frames = iter(source)
    assert isinstance(frames, types.GeneratorType)
    next(frames)
    (tmp_path / "s" / "frames" / "0002.png").write_bytes(b"broken")  # damaged after the start: read lazily
    next(frames)
    third = next(frames)  # the unreadable frame is skipped and listed, the row goes on
    assert third.name == "0003.png" and third.index == 2
    assert source.skipped == ["0002.png"]


@pytest.mark.parametrize("kind", ["folder", "video"])
def test_frames_at_positions_come_grey_where_asked(tmp_path, kind):
    import cv2

    if kind == "folder":
        write_sequence(tmp_path / "s", frames=5)
        source = ImageFolderSource(tmp_path / "s" / "frames")
    else:
        source = VideoSource(write_video(tmp_path / "tree" / "row.avi", frames=5))
    colour = {f.name: f.image for f in source.iter_at([1, 3])}
    grey = list(source.iter_at([3, 1], grey=True))
    assert [f.index for f in grey] == [1, 3] and [f.name for f in grey] == list(colour)
    for frame in grey:
        assert frame.image.shape == colour[frame.name].shape[:2] and frame.image.dtype == np.uint8
        expected = cv2.cvtColor(colour[frame.name], cv2.COLOR_BGR2GRAY).astype(int)
        assert np.abs(frame.image.astype(int) - expected).max() <= 1  # a JPEG's own grey may round apart


def test_empty_frames_folder_is_named(tmp_path):
    (tmp_path / "frames").mkdir()
    with pytest.raises(InputError, match="no images"):
        ImageFolderSource(tmp_path / "frames")


def test_video_source_counts_and_steps(tmp_path):
    video = write_video(tmp_path / "tree" / "row.avi", frames=10)
    source = VideoSource(video, step=3)
    assert source.names == ("frame_000000", "frame_000003", "frame_000006", "frame_000009")
    frames = list(source)
    assert [f.name for f in frames] == list(source.names)
    # the moving disc encodes the frame number: frame 6 has it at x = 8 + 18
    red = frames[2].image[:, :, 2].astype(int) - frames[2].image[:, :, 1]
    assert abs(np.argwhere(red > 100)[:, 1].mean() - 26) < 2


def test_not_a_video_is_named(tmp_path):
    bad = tmp_path / "clip.mp4"
    bad.write_bytes(b"nothing here")
    with pytest.raises(InputError, match=r"clip\.mp4: cannot open as a video"):
        VideoSource(bad)


def test_camera_json_round_trip(tmp_path):
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(CAMERA))
    cam = read_camera(path)
    assert (cam.width, cam.height, cam.fx, cam.cy) == (64, 48, 70.0, 24.0)


@pytest.mark.parametrize("change, message", [
    ({"fx": "70"}, "field 'fx' must be a finite number"),
    ({"width": 64.5}, "field 'width' must be a whole number"),
    ({"model": "OPENCV"}, "model must be 'PINHOLE'"),
    ({"focal": 3}, "field 'focal' is not a known key"),
    ({"cx": 1000}, r"cx must lie in \[0, 64\]"),
    ({"fy": -1}, "fy must be a positive number"),
])
def test_camera_json_errors_name_the_field(tmp_path, change, message):
    path = tmp_path / "camera.json"
    path.write_text(json.dumps({**CAMERA, **change}))
    with pytest.raises(InputError, match=message):
        read_camera(path)


def test_camera_json_missing_field_and_bad_json(tmp_path):
    path = tmp_path / "camera.json"
    path.write_text(json.dumps({k: v for k, v in CAMERA.items() if k != "cy"}))
    with pytest.raises(InputError, match="field 'cy' is missing"):
        read_camera(path)
    path.write_text('{"width": 64,\n "height": }')
    with pytest.raises(InputError, match=r"camera\.json, line 2: not valid JSON"):
        read_camera(path)


def test_dataset_discovery_one_sequence_per_tree(tmp_path):
    root = write_dataset(tmp_path / "d", trees={"tree 10": 2, "tree 2": 3, "árbol": 1}, truth={"tree 2": 7})
    (root / "notes").mkdir()  # not a sequence: skipped
    write_video(root / "tree 11" / "video.avi", frames=4)
    ds = open_dataset(root)
    assert ds.trees == ["tree 2", "tree 10", "tree 11", "árbol"]
    assert ds.ground_truth == {"tree 2": 7}
    assert ds.sequence("tree 11").is_video
    assert len(ds.sequence("tree 11").open()) == 4
    assert ds.sequence("árbol").camera is not None


def test_lone_sequence_is_a_one_tree_dataset(tmp_path):
    seq = write_sequence(tmp_path / "T7", frames=2, camera=None)
    ds = open_dataset(seq)
    assert ds.trees == ["T7"] and ds.sequences[0].camera is None
    video = write_video(tmp_path / "v" / "row3.avi", frames=3)
    assert open_dataset(video).trees == ["row3"]


def test_empty_dataset_and_missing_path_are_named(tmp_path):
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    with pytest.raises(InputError, match="no sequences found"):
        open_dataset(tmp_path / "empty")
    with pytest.raises(InputError, match="dataset not found"):
        open_dataset(tmp_path / "missing")


def test_two_videos_in_one_tree_folder_is_refused(tmp_path):
    write_video(tmp_path / "t" / "a.avi", 2)
    write_video(tmp_path / "t" / "b.avi", 2)
    with pytest.raises(InputError, match="more than one video"):
        open_sequence(tmp_path / "t")


@pytest.mark.parametrize("text, message", [
    ("name,count\na,1\n", r"line 1: the first line must be the header"),
    ("tree,count\na,1\na,2\n", r"line 3: tree 'a' is listed twice"),
    ("tree,count\na,one\n", r"line 2: count of tree 'a' must be a whole number, got 'one'"),
    ("tree,count\na,-3\n", r"line 2: count of tree 'a' must be >= 0"),
    ("tree,count\na\n", r"line 2: expected 'tree,count'"),
    ("tree,count\na,1\nzz,4\n", r"line 3: tree 'zz' has no sequence folder"),
    ("tree,count\n,4\n", r"line 2: empty tree name"),
])
def test_ground_truth_errors_name_file_and_line(tmp_path, text, message):
    path = tmp_path / "ground_truth.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=r"ground_truth\.csv, " + message):
        read_ground_truth(path, known_trees=["a", "b"])


def test_ground_truth_tolerates_bom_blank_lines_and_spaces(tmp_path):
    path = tmp_path / "ground_truth.csv"
    path.write_text("\ufefftree,count\n a , 12 \n\nb,0\n", encoding="utf-8")
    assert read_ground_truth(path, known_trees=["a", "b"]) == {"a": 12, "b": 0}


def test_an_unreadable_frames_folder_is_a_named_error(tmp_path, monkeypatch):
    from pathlib import Path

    from fruitapp.core.errors import InputError
    from fruitapp.inputs.frames import ImageFolderSource

    frames = tmp_path / "frames"
    frames.mkdir()
    real = Path.iterdir

    def refused(self):  # chmod 000 does not stop root, who runs these tests in CI
        if self == frames:
            raise PermissionError(13, "Permission denied")
        return real(self)

    monkeypatch.setattr(Path, "iterdir", refused)
    with pytest.raises(InputError, match="cannot list the folder \\(Permission denied\\)"):
        ImageFolderSource(frames)
