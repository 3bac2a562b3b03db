"""The counting speeds: a speed sets only its own settings and switches back exactly."""

import dataclasses

import pytest

from fruitapp.app.speeds import SPEEDS, speed_fields, speed_of, with_speed
from fruitapp.core.config import PRESETS, CorrectConfig, InputConfig, PipelineConfig, SfmConfig
from fruitapp.core.errors import ConfigError


def test_each_speed_is_its_preset_and_switching_back_is_exact():
    for name, speed in SPEEDS.items():
        assert with_speed(PipelineConfig(), name) == PRESETS[speed.preset]
        assert speed_of(PRESETS[speed.preset]) == name
    assert with_speed(with_speed(PipelineConfig(), "realtime"), "accurate") == PipelineConfig()
    assert speed_fields()["sfm"] == ("keyframe_parallax",)


def test_a_speed_keeps_the_thresholds_the_frame_step_and_the_model():
    mine = PipelineConfig(input=InputConfig(frame_step=3), correct=CorrectConfig(depth_factor=2.0))
    mine = dataclasses.replace(mine, segment=dataclasses.replace(mine.segment, model="/models/pears.pt"))
    fast = with_speed(mine, "realtime")
    assert fast.input.frame_step == 3 and fast.correct.depth_factor == 2.0 and fast.segment.model == "/models/pears.pt"
    assert fast.sfm.keyframe_parallax == PRESETS["realtime"].sfm.keyframe_parallax
    assert speed_of(fast) == "realtime" and speed_of(mine) == "accurate"


def test_settings_of_its_own_are_no_speed_and_an_unknown_speed_is_refused():
    assert speed_of(PipelineConfig(sfm=SfmConfig(keyframe_parallax=0.02))) is None
    with pytest.raises(ConfigError, match="unknown counting speed 'warp'.*accurate, realtime"):
        with_speed(PipelineConfig(), "warp")
