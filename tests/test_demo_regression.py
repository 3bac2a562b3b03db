"""The bundled demo orchard counts exactly as recorded: a refactoring that moves a count fails here.

The expected counts.csv files were written by ``fruitapp count data_samples/demo/PRESET`` with the
default config. A deliberate change of method (a new model, a new rule) regenerates them in its
own commit, with the counts before and after in the commit message:

    .venv/bin/fruitapp count data_samples/demo/day --out /tmp/day -q && cp /tmp/day/counts.csv tests/expected/demo_day_counts.csv
"""

from __future__ import annotations

from pathlib import Path

import pytest

from fruitapp.pipeline import count_dataset
from fruitapp.segment.infer import resolve_precision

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
    assert (tmp_path / "run" / "counts.csv").read_text() == (EXPECTED / f"demo_{preset}_counts.csv").read_text()
