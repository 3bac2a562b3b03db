"""One rule for every file fruitapp opens inside a run folder or a dataset (core.files): no link followed
out of it, nothing written through a link, only regular files of a sane size read. Each case is a
one-line error naming the file, and nothing outside the folder is read, emptied or written."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from fruitapp.cli import main
from fruitapp.core.errors import FruitappError, InputError, RunFolderError
from fruitapp.inputs.datasets import open_dataset
from fruitapp.run.runfolder import RunFolder
from tests.conftest import write_dataset, write_sequence, write_video


@pytest.fixture
def run_copy(counted_orchard, tmp_path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(counted_orchard, run)
    return run


def _precious(tmp_path: Path) -> Path:
    precious = tmp_path / "elsewhere" / "precious.txt"
    precious.parent.mkdir(parents=True, exist_ok=True)
    precious.write_text("the owner's data\n")
    return precious


def test_a_lock_linked_to_a_file_elsewhere_is_refused_and_the_file_kept(run_copy, tmp_path, capsys):
    precious = _precious(tmp_path)
    (run_copy / ".lock").unlink(missing_ok=True)
    (run_copy / ".lock").symlink_to(precious)
    assert main(["recount", str(run_copy), "-q"]) == 2
    err = capsys.readouterr().err
    assert ".lock: links out of" in err and "Traceback" not in err
    assert precious.read_text() == "the owner's data\n"


def test_a_lock_linked_to_a_file_of_the_run_is_refused_and_that_file_kept(run_copy, capsys):
    counts = (run_copy / "counts.csv").read_text()
    (run_copy / ".lock").unlink(missing_ok=True)
    (run_copy / ".lock").symlink_to(run_copy / "counts.csv")
    assert main(["recount", str(run_copy), "-q"]) == 2
    assert ".lock is a link" in capsys.readouterr().err
    assert (run_copy / "counts.csv").read_text() == counts


def test_a_lock_that_is_a_pipe_is_refused(run_copy, capsys):
    (run_copy / ".lock").unlink(missing_ok=True)
    os.mkfifo(run_copy / ".lock")
    assert main(["recount", str(run_copy), "-q"]) == 2
    assert ".lock is not a regular file" in capsys.readouterr().err


def test_a_tree_cache_linked_out_of_the_run_folder_is_never_written(run_copy, tmp_path, capsys):
    tree = sorted(p.name for p in (run_copy / "trees").iterdir())[0]
    outside = tmp_path / "elsewhere" / "cache"
    shutil.move(str(run_copy / "trees" / tree), outside)
    (run_copy / "trees" / tree).symlink_to(outside)
    before = sorted((p.name, p.stat().st_mtime_ns) for p in outside.rglob("*"))
    info = RunFolder(run_copy).read_info()
    assert main(["count", info.dataset, "--out", str(run_copy), "-q", "--force"]) == 2
    err = capsys.readouterr().err
    assert "links out of" in err and tree in err and "Traceback" not in err
    assert sorted((p.name, p.stat().st_mtime_ns) for p in outside.rglob("*")) == before


@pytest.mark.parametrize("name", ["run.json", "config.json", "counts.csv", "summary.json"])
def test_a_run_file_linked_out_is_refused_by_name(run_copy, tmp_path, name):
    precious = _precious(tmp_path)
    (run_copy / name).unlink()
    (run_copy / name).symlink_to(precious)
    run = RunFolder(run_copy)
    read = {"run.json": run.read_info, "config.json": run.read_config, "counts.csv": run.read_counts,
            "summary.json": run.read_summary}[name]
    with pytest.raises(FruitappError, match=f"{name}.*links out of"):
        read()


@pytest.mark.parametrize("kind", ["pipe", "huge", "link to /dev/zero"])
def test_a_run_file_of_the_wrong_type_or_size_is_refused(run_copy, kind):
    path = run_copy / "run.json"
    path.unlink()
    if kind == "pipe":
        os.mkfifo(path)
    elif kind == "huge":
        with open(path, "wb") as f:
            f.truncate(65 * 1024 * 1024)  # sparse: no disk used
    else:
        path.symlink_to("/dev/zero")
    with pytest.raises(RunFolderError, match="run.json"):
        RunFolder(run_copy).read_info()


def test_a_cached_stage_linked_out_of_the_run_folder_is_refused(run_copy, tmp_path):
    tree = sorted(p.name for p in (run_copy / "trees").iterdir())[0]
    detections = run_copy / "trees" / tree / "detections.npz"
    target = tmp_path / "elsewhere" / "detections.npz"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(detections), target)
    detections.symlink_to(target)
    with pytest.raises(RunFolderError, match="links out of"):
        RunFolder(run_copy).tree(tree).path("detections")


def test_a_frame_linked_out_of_the_dataset_is_refused(tmp_path, capsys):
    secret = write_sequence(tmp_path / "private" / "secret", frames=2)
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    frame = sorted((root / "t1" / "frames").iterdir())[0]
    frame.unlink()
    frame.symlink_to(sorted((secret / "frames").iterdir())[0])
    assert main(["count", str(root), "--out", str(tmp_path / "run"), "-q"]) == 2
    err = capsys.readouterr().err
    assert frame.name in err and "links out of" in err
    assert not (tmp_path / "run").exists()


def test_links_that_stay_inside_the_dataset_are_fine(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    (root / "t1" / "frames" / "0009.png").symlink_to(root / "t1" / "frames" / "0000.png")
    assert len(open_dataset(root).sequences[0].open()) == 4


@pytest.mark.parametrize("kind", ["pipe", "link to /dev/zero", "broken link"])
def test_a_video_that_is_no_file_is_an_error_not_a_missing_tree(tmp_path, kind):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    video = root / "t2" / "t2.mp4"
    video.parent.mkdir()
    if kind == "pipe":
        os.mkfifo(video)
    elif kind == "broken link":
        video.symlink_to(root / "gone.mp4")
    else:
        video.symlink_to("/dev/zero")
    with pytest.raises(InputError, match="t2.mp4"):
        open_dataset(root)


def test_a_frame_that_is_a_pipe_is_an_error(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    os.mkfifo(root / "t1" / "frames" / "0005.png")
    with pytest.raises(InputError, match="0005.png: not a regular file"):
        open_dataset(root)


def test_frames_and_a_video_in_one_sequence_is_an_error_naming_both(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    write_video(root / "t1" / "walk.mp4", frames=4)
    with pytest.raises(InputError, match=r"t1: holds both frames/ and a video \(walk.mp4\)"):
        open_dataset(root)


@pytest.mark.parametrize("name", ["ground_truth.csv", "calipers.csv"])
@pytest.mark.parametrize("kind", ["pipe", "link out"])
def test_a_dataset_table_that_is_a_pipe_or_a_link_out_is_an_error_not_ignored(tmp_path, name, kind):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    if kind == "pipe":
        os.mkfifo(root / name)
    else:
        (root / name).symlink_to(_precious(tmp_path))
    with pytest.raises(InputError, match=name):
        open_dataset(root)


def test_a_camera_json_of_gigabytes_is_refused_unread(tmp_path):
    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    with open(root / "t1" / "camera.json", "wb") as f:
        f.truncate(2 * 1024 ** 3)
    with pytest.raises(InputError, match="camera.json: cannot read camera file .*bytes, more than"):
        open_dataset(root)


RUN_FILES = ["run.json", "config.json", "counts.csv", "summary.json", ".lock", "trees/{tree}",
             "trees/{tree}/tracks.npz", "trees/{tree}/tracks.done.json", "trees/{tree}/landmarks.npz"]
KINDS = ["link out", "link to /dev/zero", "broken link", "pipe", "folder", "sparse 100 MB", "random bytes", "empty"]


def _replace(path: Path, kind: str, outside: Path, data: bytes) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()
    if kind == "link out":
        path.symlink_to(outside)
    elif kind == "link to /dev/zero":
        path.symlink_to("/dev/zero")
    elif kind == "broken link":
        path.symlink_to(path.parent / "gone")
    elif kind == "pipe":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "sparse 100 MB":
        with open(path, "wb") as f:
            f.truncate(100 * 1024 * 1024)
    else:
        path.write_bytes(data if kind == "random bytes" else b"")


def test_run_folder_files_of_any_kind_give_a_named_error_or_a_recount(counted_orchard, tmp_path_factory):
    """Fuzzing the run folder's files (links, sizes, types): `recount` ends with a count or a one-line
    error (exit 2), never a traceback or a hang, and the file a link names outside is never changed."""
    import contextlib
    import io

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    @settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.lists(st.tuples(st.sampled_from(RUN_FILES), st.sampled_from(KINDS)), min_size=1, max_size=3,
                    unique_by=lambda item: item[0]),
           st.binary(max_size=64))
    def check(changes, data):
        base = tmp_path_factory.mktemp("fuzzrun")
        run = base / "run"
        shutil.copytree(counted_orchard, run)
        outside = _precious(base)
        tree = sorted(p.name for p in (run / "trees").iterdir())[0]
        for name, kind in sorted(changes, key=lambda c: c[0].count("/")):  # a folder before its files
            path = run / name.format(tree=tree)
            if path.parent.is_dir() and not path.parent.is_symlink():
                _replace(path, kind, outside, data)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["recount", str(run), "-q"])
        assert code in (0, 2), err.getvalue()
        assert "Traceback" not in err.getvalue() and err.getvalue().count("\n") <= 1 + (code == 0) * 20
        assert outside.read_text() == "the owner's data\n"
        shutil.rmtree(base)

    check()
