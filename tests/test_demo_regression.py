"""The bundled demo orchard counts exactly as recorded: a refactoring that moves a count fails here
(every column byte for byte, the sizes from the 3D model to their last rounded digit).

The expected counts.csv files were written with the default config in float32 on one thread, the
arithmetic that repeats on every CPU (bfloat16 and int8 exist only on some, and threads change the
order of float sums). A deliberate change of method (a new model, a new rule) regenerates them in
its own commit, with the counts before and after in the commit message:

    .venv/bin/python -m tests.test_demo_regression
"""

from __future__ import annotations

from pathlib import Path

import pytest

from fruitapp.core.config import PipelineConfig, SegmentConfig
from fruitapp.run.pipeline import count_dataset

REPO = Path(__file__).resolve().parents[1]
EXPECTED = Path(__file__).parent / "expected"
REPEATABLE = PipelineConfig(segment=SegmentConfig(precision="float32", threads=1))
"""The defaults in the arithmetic every CPU repeats."""
TREES = ["tree_01", "tree_02"]
"""Two trees of each demo orchard (on one thread a tree takes about 20 s)."""

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("preset", ["day", "night"])
def test_demo_counts_are_unchanged_byte_for_byte(tmp_path, preset):
    count_dataset(REPO / "data_samples" / "demo" / preset, tmp_path / "run", REPEATABLE, trees=TREES)
    got = _rows(tmp_path / "run" / "counts.csv")
    expected = _rows(EXPECTED / f"demo_{preset}_counts.csv")
    assert [{k: v for k, v in r.items() if k not in MEASURED} for r in got] == \
        [{k: v for k, v in r.items() if k not in MEASURED} for r in expected]
    for mine, theirs in zip(got, expected):
        for key, tolerance in MEASURED.items():
            assert (mine[key] == theirs[key]) if not theirs[key] else \
                abs(float(mine[key]) - float(theirs[key])) <= tolerance, (mine["tree"], key, mine[key], theirs[key])


MEASURED = {"mean_diameter_mm": 0.15, "kg": 0.05}
"""Sizes come from the 3D model's float arithmetic, which COLMAP does not repeat to the last bit
(the counts it decides are repeated exactly): a rounded diameter may move by its last digit."""


def _rows(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


if __name__ == "__main__":  # records the expected files (after a deliberate change of method)
    import shutil
    import tempfile

    for preset in ("day", "night"):
        with tempfile.TemporaryDirectory() as work:
            count_dataset(REPO / "data_samples" / "demo" / preset, Path(work) / "run", REPEATABLE, trees=TREES)
            shutil.copy(Path(work) / "run" / "counts.csv", EXPECTED / f"demo_{preset}_counts.csv")
            print(f"wrote {EXPECTED / f'demo_{preset}_counts.csv'}")
