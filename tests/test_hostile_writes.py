"""Every file fruitapp writes goes through one writer (core.atomic): a fresh temporary file made
exclusively, renamed into place, and, for a run folder or a dataset, only inside it. Links planted
where an export, a stage or a label is written are replaced or refused, never written through."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from fruitapp.core.atomic import atomic_save_npz, atomic_write_bytes, atomic_writer
from fruitapp.core.errors import FruitappError, WriteError
from tests.test_controller import _counted


def _precious(tmp_path: Path) -> Path:
    precious = tmp_path / "elsewhere" / "precious.txt"
    precious.parent.mkdir(parents=True, exist_ok=True)
    precious.write_text("the owner's data\n")
    return precious


def _stem(controller) -> str:
    return f"{controller.loaded.dataset.name}_{time.strftime('%Y-%m-%d')}"


@pytest.mark.parametrize("planted", ["_counts.csv.part", "_report.html.part", "_counts.csv", "_report.html",
                                     "_counts.xlsx", "_trees.geojson"])
def test_a_link_planted_at_an_export_name_is_replaced_not_written_through(tmp_path, rendered_orchard,
                                                                           counted_orchard, planted):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    precious = _precious(tmp_path)
    exports = controller.loaded.run.path / "exports"
    exports.mkdir(exist_ok=True)
    (exports / f"{_stem(controller)}{planted}").symlink_to(precious)
    (controller.dataset.root / "positions.csv").write_text(
        "tree,lat,lon\n" + "".join(f"{t},{48.1 + i * 4e-5:.6f},11.5\n" for i, t in enumerate(controller.views)))
    exported = controller.export()
    assert precious.read_text() == "the owner's data\n"
    for path in (exported.counts, exported.report, exported.spreadsheet, exported.trees_map):
        assert path.is_file() and not path.is_symlink()
    exported_rows = [line.split(",")[:3] for line in exported.counts.read_text().splitlines()]
    assert exported_rows == [line.split(",")[:3] for line in controller.loaded.run.counts_path.read_text().splitlines()]


def test_an_exports_folder_linked_out_of_the_run_is_refused_and_nothing_written_there(tmp_path, rendered_orchard,
                                                                                       counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    exports = controller.loaded.run.path / "exports"
    if exports.exists():
        import shutil
        shutil.rmtree(exports)
    exports.symlink_to(elsewhere)
    with pytest.raises(WriteError, match="links out of"):
        controller.export()
    assert list(elsewhere.iterdir()) == []


def test_a_report_linked_out_of_the_run_is_replaced_by_the_new_report(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    precious = _precious(tmp_path)
    report = controller.loaded.run.report_path
    report.unlink(missing_ok=True)
    report.symlink_to(precious)
    controller.export()
    assert precious.read_text() == "the owner's data\n" and report.is_file() and not report.is_symlink()


def test_a_stage_written_into_a_tree_folder_linked_out_of_the_run_is_refused(tmp_path):
    run, elsewhere = tmp_path / "run", tmp_path / "elsewhere"
    elsewhere.mkdir()
    (run / "trees").mkdir(parents=True)
    (run / "trees" / "t1").symlink_to(elsewhere)
    with pytest.raises(WriteError, match="links out of"):
        atomic_save_npz(run / "trees" / "t1" / "tracks.npz", {"a": np.zeros(3)}, run)
    assert list(elsewhere.iterdir()) == []


def test_the_writer_never_follows_a_link_planted_under_a_temporary_name(tmp_path, monkeypatch):
    # the temporary name is random and created exclusively: even a link at every name mkstemp could
    # pick is never opened (the planted one is where a guess would put it)
    precious = _precious(tmp_path)
    target = tmp_path / "run" / "counts.csv"
    target.parent.mkdir()
    for guess in (".part", ".tmp", ".tmp-counts.csv-"):
        (target.parent / f"{target.name}{guess}").symlink_to(precious)
    atomic_write_bytes(target, b"tree,count\n", tmp_path / "run")
    assert precious.read_text() == "the owner's data\n" and target.read_bytes() == b"tree,count\n"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "counts.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_writer(target, tmp_path) as handle:
        handle.write(b"half")
        raise RuntimeError("killed")
    assert target.read_text() == "old\n" and os.listdir(tmp_path) == ["counts.csv"]


def test_a_label_frame_copy_never_writes_through_a_planted_link(tmp_path):
    from fruitapp.adapt.labelstore import images_dir, label_stem, save_frame_labels
    from fruitapp.inputs.datasets import open_dataset
    from tests.conftest import write_dataset

    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    precious = _precious(tmp_path)
    dataset = open_dataset(root)
    frame_file = sorted((root / "t1" / "frames").iterdir())[1]
    images = images_dir(root)
    images.mkdir(parents=True)
    stem = label_stem("t1", 1)
    (images / f".{stem}{frame_file.suffix}.tmp").symlink_to(precious)  # where the old copy went
    import cv2
    save_frame_labels(dataset, "t1", 1, [[10, 10, 4]], cv2.imread(str(frame_file)), frame_file)
    assert precious.read_text() == "the owner's data\n"
    assert (images / f"{stem}{frame_file.suffix}").read_bytes() == frame_file.read_bytes()


def test_a_labels_folder_linked_out_of_the_dataset_is_refused(tmp_path):
    from fruitapp.adapt.labelstore import save_frame_labels
    from fruitapp.inputs.datasets import open_dataset
    from tests.conftest import frame_image, write_dataset

    root = write_dataset(tmp_path / "orchard", trees={"t1": 3})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (root / "labels").symlink_to(elsewhere)
    with pytest.raises(FruitappError, match="links out of"):
        save_frame_labels(open_dataset(root), "t1", 1, [[10, 10, 4]], frame_image(1))
    assert list(elsewhere.rglob("*.*")) == []
