"""The bundled demo orchard counts exactly as recorded: a refactoring that moves a count fails here
(every column byte for byte, the sizes from the 3D model to their last rounded digit).

The expected counts.csv files were written by ``fruitapp count data_samples/demo/PRESET`` with the
default config. A deliberate change of method (a new model, a new rule) regenerates them in its
own commit, with the counts before and after in the commit message:

    .venv/bin/fruitapp count data_samples/demo/day --out /tmp/day -q && cp /tmp/day/counts.csv tests/expected/demo_day_counts.csv
"""

from __future__ import annotations

from pathlib import Path

import pytest

from fruitapp.run.pipeline import count_dataset
from fruitapp.segment.network import resolve_precision

REPO = Path(__file__).resolve().parents[1]
EXPECTED = Path(__file__).parent / "expected"
RECORDED_PRECISION = "bfloat16"
"""The arithmetic the expected files were counted with (``segment.precision: auto`` on an AVX-512
BF16 CPU); float32 gives other, equally valid blobs."""

pytestmark = pytest.mark.slow


@pytest.mark.skipif(resolve_precision("auto") != RECORDED_PRECISION,
                    reason=f"the expected counts were recorded in {RECORDED_PRECISION}; this CPU runs "
                           f"{resolve_precision('auto')}")
@pytest.mark.parametrize("preset", ["day", "night"])
def test_demo_counts_are_unchanged_byte_for_byte(tmp_path, preset):
    count_dataset(REPO / "data_samples" / "demo" / preset, tmp_path / "run")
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
