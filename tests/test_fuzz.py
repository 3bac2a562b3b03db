"""Parsers under random input (hypothesis): whatever the bytes, only fruitapp's own errors come out."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fruitapp.core.errors import FruitappError
from fruitapp.inputs.datasets import read_camera, read_ground_truth
from fruitapp.segment.labels import read_coco, read_svg_circles, read_yolo

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=12)
camera_like = st.fixed_dictionaries({}, optional={k: json_values for k in ("model", "width", "height", "fx", "fy", "cx", "cy")})
coco_like = st.fixed_dictionaries({}, optional={
    "images": st.lists(st.fixed_dictionaries({}, optional={"id": json_values, "file_name": json_values,
                                                           "width": json_values, "height": json_values}), max_size=3),
    "annotations": st.lists(st.fixed_dictionaries({}, optional={"image_id": json_values, "bbox": json_values,
                                                                "segmentation": json_values, "category_id": json_values}),
                            max_size=3),
    "categories": json_values})


def _parse(suffix: str, data: bytes, parse):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"file{suffix}"
        path.write_bytes(data)
        try:
            parse(path)
        except FruitappError:
            pass  # ours: named, explained


@FUZZ
@given(st.one_of(camera_like.map(lambda d: json.dumps(d).encode()), st.binary(max_size=200)))
def test_camera_json(data):
    _parse(".json", data, read_camera)


csv_lines = st.lists(st.lists(st.text(alphabet="ab1-2.5x, \t\"e", max_size=8), min_size=0, max_size=3)
                     .map(lambda cells: ",".join(cells)), max_size=6)


@FUZZ
@given(st.one_of(csv_lines.map(lambda lines: ("tree,count\n" + "\n".join(lines)).encode()), st.binary(max_size=200)))
def test_ground_truth_csv(data):
    _parse(".csv", data, lambda p: read_ground_truth(p, known_trees=["a", "b"]))


yolo_lines = st.lists(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(str),
                                         st.integers(-5, 5).map(str), st.text(max_size=4)), max_size=6)
                      .map(" ".join), max_size=6)


@FUZZ
@given(st.one_of(yolo_lines.map(lambda lines: "\n".join(lines).encode()), st.binary(max_size=200)))
def test_yolo_labels(data):
    _parse(".txt", data, lambda p: read_yolo(p, 640, 480))


svg_attrs = st.dictionaries(st.sampled_from(["cx", "cy", "r", "width", "height", "x"]),
                            st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(str), st.text(max_size=5)),
                            max_size=4)


@FUZZ
@given(st.one_of(
    st.tuples(svg_attrs, st.lists(svg_attrs, max_size=4)).map(
        lambda t: ("<svg " + " ".join(f'{k}="{v}"' for k, v in t[0].items()) + ">"
                   + "".join("<circle " + " ".join(f'{k}="{v}"' for k, v in c.items()) + "/>" for c in t[1])
                   + "</svg>").encode()),
    st.binary(max_size=200)))
def test_svg_circles(data):
    _parse(".svg", data, read_svg_circles)


@FUZZ
@given(st.one_of(coco_like.map(lambda d: json.dumps(d).encode()), json_values.map(lambda v: json.dumps(v).encode()),
                 st.binary(max_size=200)))
def test_coco_json(data):
    _parse(".json", data, read_coco)
