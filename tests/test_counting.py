"""The safety net: a tree whose segmentation looks wrong is flagged, never silently counted."""

from __future__ import annotations

import json

import pytest
from conftest import write_dataset

from fruitapp.count.counting import DetectionSummary, check_trees


def _s(blobs, scale=0.6):
    return DetectionSummary(frames=30, blobs_per_frame=blobs, inference_scale=scale)


def test_a_nearly_empty_tree_is_flagged_even_alone():
    warnings = check_trees({"t1": _s(0.4, 0.13)})
    assert "only 0.4 fruit blobs per frame (inference scale 0.13)" in warnings["t1"]
    assert check_trees({"t1": _s(25.0)}) == {}


def test_a_tree_far_from_its_neighbours_is_flagged():
    trees = {"a": _s(30, 0.6), "b": _s(28, 0.65), "c": _s(31, 0.58), "odd": _s(6, 0.13)}
    warnings = check_trees(trees)
    assert set(warnings) == {"odd"}
    assert "inference scale 0.13 against 0.60" in warnings["odd"] and "6.0 fruit blobs per frame against 30.0" in warnings["odd"]
    # one neighbour is no crowd: only the absolute rule applies
    assert check_trees({"a": _s(30, 0.6), "odd": _s(6, 0.13)}) == {}


@pytest.mark.parametrize("cli", [False, True])
def test_a_flagged_tree_says_so_in_counts_summary_and_console(tmp_path, capsys, monkeypatch, cli):
    import toy_pipeline

    from fruitapp.cli import main
    from fruitapp.core.config import PipelineConfig
    from fruitapp.run.pipeline import count_dataset, recount

    root = write_dataset(tmp_path / "orchard", trees={"good1": 3, "good2": 3, "bare": 3})
    import cv2
    import numpy as np

    for frame in (root / "bare" / "frames").iterdir():  # no red disc: nothing to find
        cv2.imwrite(str(frame), np.full((48, 64, 3), 90, np.uint8))
    run = tmp_path / "run"
    if cli:
        import fruitapp.run.pipeline as pipeline

        monkeypatch.setattr(pipeline, "Pipeline", lambda: toy_pipeline.PIPELINE)
        assert main(["count", str(root), "--out", str(run), "-q"]) == 0
        assert "bare: WARNING: only 0.0 fruit blobs per frame" in capsys.readouterr().err
    else:
        count_dataset(root, run, PipelineConfig(), pipeline=toy_pipeline.PIPELINE)
    rows = {line.split(",")[0]: line for line in (run / "counts.csv").read_text().splitlines()[1:]}
    assert "WARNING: only 0.0 fruit blobs per frame" in rows["bare"] and "WARNING" not in rows["good1"]
    summary = json.loads((run / "summary.json").read_text())
    assert set(summary["warnings"]) == {"bare"}
    results = recount(run, pipeline=toy_pipeline.PIPELINE)  # a re-count keeps the warning
    assert [r.tree for r in results if r.warning] == ["bare"]
