"""The tracking seam: TrackConfig.method picks the tracker, and the second one (ByteTrack, from the
`trackers` package) gives the same kind of tracks on the same detections."""

from __future__ import annotations

import numpy as np
import pytest

from fruitapp.core.config import TRACK_METHODS, PipelineConfig, TrackConfig
from fruitapp.core.errors import ConfigError
from fruitapp.track.methods import TRACKERS, track_with
from tests.test_track import _moving_scene


def test_every_method_the_config_accepts_has_a_tracker():
    assert set(TRACKERS) == set(TRACK_METHODS)
    with pytest.raises(ConfigError, match="track.method"):
        TrackConfig(method="sort")


@pytest.mark.parametrize("method", TRACK_METHODS)
def test_each_tracker_follows_every_fruit_of_a_sliding_camera(method):
    grays, detections, xs = _moving_scene(shift=6.0, frames=40)
    in_view = [sum(10 < x - int(6.0 * k) < 470 for k in range(40)) for x in xs]
    tracks = track_with(grays, detections, TrackConfig(method=method))
    long = [t for t in tracks.tracks if t.age >= 5]
    assert sorted(t.age for t in long) == sorted(n for n in in_view if n >= 5)  # one track per fruit, whole
    for t in long:  # each track is one fruit's detections, in its own frames
        assert np.allclose(np.diff(t.centers[:, 0]), -6.0, atol=1.01)
        for k, j, box in zip(t.frames, t.detection_indices, t.boxes):
            assert np.array_equal(detections.frames[k].boxes[j], box)
    assert tracks.frames_in_view == pytest.approx(480 / 6.0, rel=0.05)


def test_the_tracker_is_chosen_from_the_command_line_and_the_config(tmp_path):
    from fruitapp.cli import build_parser
    from fruitapp.cli.options import base_config, config_from_args

    args = build_parser().parse_args(["count", "DATA", "--out", str(tmp_path), "--tracker", "bytetrack"])
    assert config_from_args(args, base_config(args)).track.method == "bytetrack"
    (tmp_path / "c.json").write_text('{"track": {"method": "bytetrack"}}')
    assert PipelineConfig.from_json(tmp_path / "c.json").track.method == "bytetrack"
