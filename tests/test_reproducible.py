"""A count repeats: one orchard counted twice, with the same settings, gives the same counts.csv byte
for byte and the same 3D model (issue 53, item 10: two clean counts gave tree_02 69 and 67, from
COLMAP's worker threads deciding image ids, each pair's RANSAC draws and the mapper's parallel work)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from fruitapp.cli import main

STAGES = ("detections", "tracks", "sfm", "landmarks")


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


def test_one_orchard_counted_twice_gives_no_wrong_second_count(rendered_orchard, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["count", str(rendered_orchard), "--out", str(first), "-q"]) == 0
    # the second in a fresh process hashing strings another way (a set's order must not reach a count),
    # one tree after the other (--overlap off gives the same counts, only later)
    done = subprocess.run([sys.executable, "-m", "fruitapp.cli", "count", str(rendered_orchard), "--out", str(second),
                           "--overlap", "off", "-q"], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONHASHSEED": "12345"})
    assert done.returncode == 0, done.stderr

    assert (first / "counts.csv").read_bytes() == (second / "counts.csv").read_bytes()
    trees = sorted(p.name for p in (first / "trees").iterdir())
    assert trees == ["tree_01", "tree_02"]
    for tree in trees:
        model = _arrays(first / "trees" / tree / "sfm.npz")
        # a failed model repeats trivially: this one must have registered its frames
        assert str(model["mode"]) in ("fruit", "full") and model["registered"].sum() >= 10, (tree, model["message"])
        for stage in STAGES:
            mine, theirs = _arrays(first / "trees" / tree / f"{stage}.npz"), _arrays(second / "trees" / tree / f"{stage}.npz")
            assert sorted(mine) == sorted(theirs), (tree, stage)
            for key, value in mine.items():
                assert np.array_equal(value, theirs[key], equal_nan=value.dtype.kind in "fc"), (tree, stage, key)
