"""Every CSV fruitapp reads goes through one reader with limits: a field of hundreds of thousands of
characters, or text the csv module cannot parse, is a one-line error naming the file and line."""

from __future__ import annotations

import pytest

from fruitapp.core.errors import InputError
from fruitapp.inputs.datasets import read_calipers, read_ground_truth, read_tree_spans
from fruitapp.metrics.tables import read_counts


@pytest.mark.parametrize("reader, header", [(read_ground_truth, "tree,count"), (read_calipers, "tree,diameter_mm"),
                                            (read_tree_spans, "tree,start_frame,end_frame"),
                                            (read_counts, "tree,uncorrected,corrected,ground_truth")])
def test_a_huge_field_is_an_error_naming_the_line(tmp_path, reader, header):
    path = tmp_path / "table.csv"
    path.write_text(f"{header}\nt1,{'9' * 200_000},1,1\n")
    with pytest.raises(InputError, match=r"line 2: a field over 131,072 characters"):
        reader(path)
    path.write_text(f"{header}\nt1,{'9' * 5_000},1,1\n")
    with pytest.raises(InputError, match=r"line 2: a field of 5,000 characters \(at most 4,096\)"):
        reader(path)


def test_a_csv_the_reader_cannot_parse_is_an_error_naming_the_file(tmp_path):
    path = tmp_path / "ground_truth.csv"
    path.write_text('tree,count\n"t1\x00,3\n')
    with pytest.raises(InputError, match="ground_truth.csv"):
        read_ground_truth(path)
