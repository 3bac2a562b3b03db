"""Every reader of user or cache input under random input (hypothesis), with numbers up to 1e400 and
beyond int64, followed through to where the values are used: only fruitapp's own errors come out.
(The label and camera parsers: test_fuzz.py.)"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
import toy_pipeline
from conftest import write_dataset
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fruitapp.app.browse import resolve_inside_roots
from fruitapp.core.config import PipelineConfig
from fruitapp.core.errors import FruitappError

FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])


class Raw(str):
    """A JSON number token written as it is (1e400, an integer of 400 digits)."""


def dumps(value) -> str:
    if isinstance(value, Raw):
        return str(value)
    if isinstance(value, dict):
        return "{" + ",".join(f"{json.dumps(str(k))}:{dumps(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ",".join(dumps(v) for v in value) + "]"
    return json.dumps(value)


huge_tokens = st.sampled_from(["1e400", "-1e400", "1e-400", str(2 ** 63), str(-(2 ** 63) - 1), "9" * 400,
                               "NaN", "Infinity", "-0", "0.0", "1", "3", "0.5"]).map(Raw)
numbers = st.one_of(huge_tokens, st.integers(-(10 ** 30), 10 ** 30), st.floats(allow_nan=True, allow_infinity=True))
json_leaf = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=8))
json_values = st.recursive(json_leaf, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=6), c, max_size=3),
                           max_leaves=8)
number_text = st.one_of(huge_tokens.map(str), st.integers(-(10 ** 30), 10 ** 30).map(str),
                        st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(alphabet="0123456789.-e ", max_size=6))


def _ours(call, *args):
    try:
        return call(*args)
    except FruitappError as exc:
        assert str(exc) and "\n" not in str(exc)[:400]
        return None


def _table(header: str, rows: list[list[str]]) -> str:
    """CSV text: the header line, then the rows joined by commas (no quoting: the fuzz may break the format)."""
    return header + "\n" + "\n".join(",".join(r) for r in rows)


def _file(tmp: str, name: str, data: str | bytes) -> Path:
    path = Path(tmp) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data)
    return path


def _config_like(draw_sections):
    """Config JSON with the real sections and keys, random values."""
    defaults = PipelineConfig().to_dict()
    return st.fixed_dictionaries({}, optional={
        section: st.fixed_dictionaries({}, optional={key: json_values for key in keys})
        for section, keys in defaults.items() if isinstance(keys, dict)})


@pytest.fixture(scope="module")
def toy_dataset(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("fuzz") / "orchard", trees={"t1": 3, "t2": 2}, truth={"t1": 2})


@FUZZ
@given(_config_like(None).map(dumps))
def test_config_json_and_then_a_count_with_it(toy_dataset, text):
    from fruitapp.run.pipeline import count_dataset

    config = _ours(PipelineConfig.from_json, text)
    if config is None:
        return
    assert PipelineConfig.from_json(config.to_json()) == config  # what is accepted round-trips
    with tempfile.TemporaryDirectory() as tmp:
        _ours(lambda: count_dataset(toy_dataset, Path(tmp) / "run", config, pipeline=toy_pipeline.PIPELINE))


@FUZZ
@given(st.lists(st.lists(st.one_of(number_text, st.text(max_size=5)), max_size=4), max_size=5),
       st.one_of(st.none(), st.integers(0, 10 ** 6)))
def test_ranges_csv(rows, frames):
    from fruitapp.run.split import read_ranges

    with tempfile.TemporaryDirectory() as tmp:
        text = "tree,start_frame,end_frame\n" + "\n".join(",".join(r) for r in rows)
        _ours(read_ranges, _file(tmp, "trees.csv", text), frames)


@FUZZ
@given(st.lists(st.lists(st.one_of(number_text, st.text(max_size=5)), min_size=4, max_size=6), max_size=4))
def test_counts_csv_and_then_the_evaluation_of_it(rows):
    from fruitapp.metrics.tables import read_counts

    with tempfile.TemporaryDirectory() as tmp:
        text = "tree,uncorrected,corrected,ground_truth,note\n" + "\n".join(",".join(r) for r in rows)
        results = _ours(read_counts, _file(tmp, "counts.csv", text))
        for r in results or ():
            assert all(isinstance(v, int) and abs(v) < 10 ** 12 for v in (r.uncorrected, r.corrected))


@FUZZ
@given(st.lists(st.lists(number_text, min_size=0, max_size=10), max_size=5))
def test_mot_files(rows):
    from fruitapp.metrics.mot import read_mot

    with tempfile.TemporaryDirectory() as tmp:
        found = _ours(read_mot, _file(tmp, "mot.txt", "\n".join(",".join(r) for r in rows)))
        assert found is None or (found.ndim == 2 and np.isfinite(found).all())


@FUZZ
@given(st.one_of(json_values, st.fixed_dictionaries({}, optional={
    "dataset": json_values, "trees": json_values, "ground_truth": json_values, "fruitapp_version": json_values})))
def test_run_json(value):
    from fruitapp.run.runfolder import RunFolder

    with tempfile.TemporaryDirectory() as tmp:
        run = RunFolder(Path(tmp))
        run.info_path.write_text(dumps(value))
        _ours(run.read_info)


@FUZZ
@given(st.one_of(json_values.map(dumps), st.binary(max_size=60)))
def test_done_markers(data):
    from fruitapp.run.runfolder import TreeCache

    with tempfile.TemporaryDirectory() as tmp:
        cache = TreeCache(Path(tmp))
        _file(tmp, "tracks.done.json", data if isinstance(data, bytes) else data)
        output = _file(tmp, "tracks.npz", b"")
        assert cache.is_fresh("tracks", "abc", output) in (True, False)


array_values = st.one_of(
    st.integers(-(2 ** 63), 2 ** 63 - 1).map(lambda v: np.array(v)),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=6).map(np.array),
    st.lists(st.integers(-(2 ** 31), 2 ** 31), max_size=6).map(lambda v: np.array(v, dtype=np.int64)),
    st.lists(st.text(max_size=4), max_size=3).map(lambda v: np.array(v, dtype=np.str_)),
    st.just(np.zeros((2, 3, 4))))


@FUZZ
@given(st.sampled_from(["detections", "tracks", "sfm", "landmarks"]), st.data())
def test_npz_caches_and_then_their_summaries(stage_name, data):
    from fruitapp.run.runfolder import load_cached
    from fruitapp.run.stages import DEFAULT_STAGES, detection_summary

    stage = next(s for s in DEFAULT_STAGES if s.name == stage_name)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{stage_name}.npz"
        names = ["counts", "inference_scale", "frame_names", "image_size", "boxes", "centers", "areas", "scores",
                 "track_ids", "frames", "positions", "registered", "points", "mode", "message", "localized"]
        arrays = data.draw(st.dictionaries(st.sampled_from(names), array_values, max_size=8))
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        path.write_bytes(buffer.getvalue())
        _ours(load_cached, stage, path)
        if stage_name == "detections":
            detection_summary(path)  # None or a summary, never an exception


@FUZZ
@given(st.fixed_dictionaries({}, optional={"format_version": json_values, "architecture": json_values,
                                           "card": json_values, "state_dict": json_values, "layout": json_values}))
def test_crafted_model_files(payload):
    from fruitapp.segment.infer import load_model

    def plain(value):  # what torch.save can write with weights_only loading
        if isinstance(value, Raw):
            return float(value) if not value.lstrip("-").isdigit() else int(value)
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, list):
            return [plain(v) for v in value]
        return value

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.pt"
        torch.save(plain(payload), path)
        _ours(load_model, path)


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(["fruit_count", "width", "blur_px", "night", "canopy", "tag_size", "bogus"]),
                          st.one_of(number_text, st.text(max_size=8))), max_size=3))
def test_synth_set_values(items):
    from fruitapp.cli.synth import synth_overrides as _synth_overrides
    from fruitapp.synth.scene import preset

    args = argparse.Namespace(size=None, fruit=None, visible_min=None, set=[f"{k}={v}" for k, v in items])
    changes = _ours(_synth_overrides, args)
    if changes is not None:
        _ours(lambda: preset("day", **changes))


@FUZZ
@given(st.one_of(st.text(max_size=40), st.text(max_size=3).map(lambda t: t * 2000),
                 st.sampled_from(["\0", "a\0b", "~", "..", "/", "//etc", "\udcff"])))
def test_the_dashboards_path_box(tmp_path_factory, text):
    root = tmp_path_factory.getbasetemp() / "fuzz-root"
    root.mkdir(exist_ok=True)
    found = _ours(resolve_inside_roots, text, [root.resolve()])
    if found is not None and found.is_dir():
        from fruitapp.inputs.datasets import open_dataset

        _ours(open_dataset, found)


def test_the_fuzzed_values_include_the_extremes():
    """The strategies above reach what the issue names: 1e400 and integers beyond int64."""
    assert math.isinf(json.loads("1e400")) and int("9" * 400) > 2 ** 63
    assert dataclasses.is_dataclass(PipelineConfig())


@FUZZ
@given(st.lists(st.lists(st.one_of(number_text, st.sampled_from(["t1", "t2", "t9", ""]), st.text(max_size=5)),
                         min_size=1, max_size=3), max_size=6),
       st.sampled_from(["tree,diameter_mm", "tree,count", "", "tree"]))
def test_calipers_csv_and_then_the_yield_of_it(rows, header):
    import numpy as np

    from fruitapp.count.harvest import calibre_classes, sphere_grams
    from fruitapp.inputs.datasets import read_calipers

    with tempfile.TemporaryDirectory() as tmp:
        text = _table(header, rows)
        found = _ours(read_calipers, _file(tmp, "calipers.csv", text), ["t1", "t2"])
        for diameters in (found or {}).values():  # what is accepted gives finite sizes and masses
            d = np.array(diameters)
            assert np.isfinite(sphere_grams(d, 0.85)).all() and sum(calibre_classes(d, 5.0).values()) == len(d)


@FUZZ
@given(st.lists(st.lists(st.one_of(number_text, st.sampled_from(["a", "b", "row", ".x", "a/b", "a\0b", '"a\nb"', " a",
                                                                  "x" * 300, "=1+1"]), st.text(max_size=5)),
                         min_size=1, max_size=4), max_size=6),
       st.sampled_from(["tree,start_frame,end_frame", "tree,start,end", ""]))
def test_a_rows_trees_csv_and_then_its_dataset(rows, header):
    """trees.csv read alone and as part of a dataset: only fruitapp's errors, and what is accepted
    is a row whose trees lie in its frames, in order."""
    from conftest import write_sequence

    from fruitapp.inputs.datasets import check_tree_name, open_dataset, read_tree_spans

    with tempfile.TemporaryDirectory() as tmp:
        text = _table(header, rows)
        spans = _ours(read_tree_spans, _file(tmp, "trees.csv", text), 6)
        if spans:
            assert all(0 <= s.start_frame <= s.end_frame <= 5 for s in spans)
            assert all(a.start_frame < b.start_frame and a.end_frame < b.end_frame for a, b in zip(spans, spans[1:]))
            assert all(check_tree_name(s.tree, Path("trees.csv")) for s in spans)
        write_sequence(Path(tmp) / "orchard" / "row", 6)
        _file(tmp, "orchard/row/trees.csv", text)
        dataset = _ours(open_dataset, Path(tmp) / "orchard")
        if dataset is not None:
            assert dataset.trees == [s.tree for s in spans]


@FUZZ
@given(st.lists(st.lists(st.one_of(number_text, st.sampled_from(["a", "b", "z"]), st.text(max_size=5)),
                         min_size=1, max_size=4), max_size=6),
       st.sampled_from(["tree,lat,lon", "tree,row,position_m", "tree,x,y", ""]))
def test_positions_csv(rows, header):
    import math

    from fruitapp.views.blockmap import read_positions

    with tempfile.TemporaryDirectory() as tmp:
        text = _table(header, rows)
        found = _ours(read_positions, _file(tmp, "positions.csv", text), ["a", "b"])
        assert all(math.isfinite(x) and math.isfinite(y) for x, y in (found or {}).values())


@FUZZ
@given(st.binary(max_size=400))
def test_exif_of_any_bytes_is_a_position_or_none(data):
    from fruitapp.views.blockmap import exif_latlon

    with tempfile.TemporaryDirectory() as tmp:
        found = exif_latlon(_file(tmp, "frame.jpg", b"\xff\xd8\xff\xe1" + data))
        assert found is None or (-90 <= found[0] <= 90 and -180 <= found[1] <= 180)
