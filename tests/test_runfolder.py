import os
import subprocess
import sys

import numpy as np
import pytest

from fruitapp.core.atomic import atomic_directory, atomic_save_npz, atomic_write_text, load_npz, remove_stale_temporaries
from fruitapp.core.errors import RunFolderError
from fruitapp.run.runfolder import RunFolder, RunInfo


def leftovers(folder):
    return [p.name for p in folder.rglob("*") if ".tmp-" in p.name]


def test_atomic_write_replaces_whole_file(tmp_path):
    target = tmp_path / "sub" / "counts.csv"
    atomic_write_text(target, "old\n")
    atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n"
    assert leftovers(tmp_path) == []


def test_failed_write_keeps_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "summary.json"
    atomic_write_text(target, "old")

    def crash(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(target, "new")
    with pytest.raises(OSError):
        atomic_save_npz(tmp_path / "x.npz", {"a": np.zeros(3)})
    monkeypatch.undo()
    assert target.read_text() == "old"
    assert leftovers(tmp_path) == []


def test_npz_round_trip_without_pickle(tmp_path):
    atomic_save_npz(tmp_path / "d.npz", {"a": np.arange(4), "names": np.array(["x", "ü"])})
    back = load_npz(tmp_path / "d.npz")
    assert back["a"].tolist() == [0, 1, 2, 3] and back["names"].tolist() == ["x", "ü"]


def test_atomic_directory_swaps_in_whole_or_not_at_all(tmp_path):
    target = tmp_path / "sfm"
    with atomic_directory(target) as tmp:
        (tmp / "cameras.bin").write_text("v1")
    with pytest.raises(RuntimeError):
        with atomic_directory(target) as tmp:
            (tmp / "cameras.bin").write_text("half")
            raise RuntimeError("killed")
    assert (target / "cameras.bin").read_text() == "v1"
    with atomic_directory(target) as tmp:
        (tmp / "cameras.bin").write_text("v2")
    assert (target / "cameras.bin").read_text() == "v2"
    assert leftovers(tmp_path) == []


def test_second_writer_is_refused_by_the_lock(tmp_path):
    run = RunFolder(tmp_path / "run")
    with run.lock():
        with pytest.raises(RunFolderError, match=r"another fruitapp run is writing this run folder \(pid \d+\)"):
            with RunFolder(tmp_path / "run").lock():
                pass
    with run.lock():  # released: usable again
        pass


def test_lock_held_by_another_process_is_refused(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from fruitapp.run.runfolder import RunFolder\n"
        f"with RunFolder({str(tmp_path / 'run')!r}).lock():\n"
        "    print('locked', flush=True); time.sleep(30)")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(RunFolderError, match=f"pid {holder.pid}"):
            with RunFolder(tmp_path / "run").lock():
                pass
    finally:
        holder.kill()
        holder.wait()
    with RunFolder(tmp_path / "run").lock():  # a killed holder's lock is gone with it
        pass


def test_stale_temporaries_are_removed_when_a_run_starts(tmp_path):
    tree = tmp_path / "run" / "trees" / "t1"
    tree.mkdir(parents=True)
    (tree / ".tmp-detections.npz-abc.npz").write_bytes(b"half")
    (tree / ".tmp-sfm-xyz").mkdir()
    (tree / "detections.npz").write_bytes(b"keep")
    with RunFolder(tmp_path / "run").lock():
        pass
    assert sorted(p.name for p in tree.iterdir()) == ["detections.npz"]
    assert remove_stale_temporaries(tmp_path / "missing") == 0


@pytest.mark.parametrize("name", ["", ".", "..", "a/b"])
def test_tree_names_that_escape_the_folder_are_refused(tmp_path, name):
    with pytest.raises(RunFolderError):
        RunFolder(tmp_path).tree(name)


def test_run_path_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(RunFolderError, match="not a folder"):
        RunFolder(tmp_path / "f")


def test_written_files_are_readable_by_others(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "x")
    atomic_save_npz(tmp_path / "b.npz", {"a": np.zeros(1)})
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.npz").stat().st_mode & 0o777 == 0o644


def test_run_files_through_the_run_folder(tmp_path):
    from fruitapp.core.config import CorrectConfig, PipelineConfig
    from fruitapp.core.types import TreeResult

    run = RunFolder(tmp_path / "run")
    with pytest.raises(RunFolderError, match="not a run folder"):
        run.read_info()
    config = PipelineConfig(correct=CorrectConfig(size_min=0.6))
    with run.lock():
        run.start(RunInfo(dataset="/data/orchard", trees=("a", "b"), ground_truth={"a": 3}), config)
        run.write_counts([TreeResult("a", 4, 3, 3), TreeResult("b", 2, 2)], failed={"c": "broken"})
    assert run.read_info() == RunInfo(dataset="/data/orchard", trees=("a", "b"), ground_truth={"a": 3})
    assert run.read_config() == config
    assert [r.tree for r in run.read_counts()] == ["a", "b"]
    assert run.read_summary()["failed_trees"] == {"c": "broken"}


@pytest.mark.parametrize("text, why", [("{not json", "not JSON"), ('{"dataset": "/d", "trees": "a"}', "trees"),
                                       ('{"dataset": "/d", "trees": ["a"], "ground_truth": {"a": -1}}', "ground_truth"),
                                       ("[1, 2]", "not a JSON object")])
def test_a_damaged_run_file_is_named(tmp_path, text, why):
    run = RunFolder(tmp_path)
    run.info_path.write_text(text)
    with pytest.raises(RunFolderError, match=f"run.json: damaged run file.*{why}"):
        run.read_info()


def test_a_truncated_cache_file_is_a_run_folder_error(tmp_path):
    from fruitapp.run.runfolder import load_cached
    from fruitapp.run.stages import DEFAULT_STAGES

    tracks = next(s for s in DEFAULT_STAGES if s.name == "tracks")
    path = tmp_path / "tracks.npz"
    atomic_save_npz(path, {"track_ids": np.arange(3)})
    path.write_bytes(path.read_bytes()[:20])
    with pytest.raises(RunFolderError, match="damaged cached tracks"):
        load_cached(tracks, path)
