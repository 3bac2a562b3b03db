import dataclasses
import json

import pytest

from fruitapp.core.config import PRESETS, CorrectConfig, PipelineConfig, TrackConfig, preset
from fruitapp.core.errors import ConfigError


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_round_trips_through_json(name, tmp_path):
    config = preset(name)
    path = tmp_path / "config.json"
    config.to_json(path)
    assert PipelineConfig.from_json(path) == config
    assert PipelineConfig.from_json(config.to_json()) == config


def test_missing_keys_take_defaults():
    config = PipelineConfig.from_dict({"correct": {"size_max": 3}})
    assert config.correct.size_max == 3.0
    assert config.correct.size_min == CorrectConfig().size_min
    assert config.track == TrackConfig()


def test_configs_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PipelineConfig().correct.size_min = 1  # type: ignore[misc]


@pytest.mark.parametrize("data, names", [
    ({"corect": {}}, "corect is not a known key"),
    ({"correct": {"size_mni": 1}}, "correct.size_mni is not a known key; known keys in correct: "),
    ({"segment": {"threshold": 0.5, "colour": 1}}, "segment.colour is not a known key"),
])
def test_unknown_keys_are_rejected_by_name(data, names):
    with pytest.raises(ConfigError, match=names):
        PipelineConfig.from_dict(data)


@pytest.mark.parametrize("data, names", [
    ({"\n": None}, r"^'\\n' is not a known key"),
    ({"correct": {"size\tmin": 1}}, r"^correct\.'size\\tmin' is not a known key"),
    ({"correct": {" size_min": 1}}, r"^correct\.' size_min' is not a known key"),
])
def test_a_key_that_cannot_be_printed_is_quoted_and_the_error_stays_one_line(data, names):
    with pytest.raises(ConfigError, match=names) as caught:
        PipelineConfig.from_dict(data)
    assert "\n" not in str(caught.value) and "\t" not in str(caught.value)


def test_a_run_json_count_under_a_key_with_a_newline_names_it_on_one_line(tmp_path):
    from fruitapp.core.errors import FruitappError
    from fruitapp.run.runfolder import RunFolder

    run = RunFolder(tmp_path)
    run.info_path.write_text(json.dumps({"dataset": "d", "trees": ["tree\n1"], "ground_truth": {"tree\n1": 2.5}}))
    with pytest.raises(FruitappError, match=r"ground_truth\.'tree\\n1' must be a whole number") as caught:
        run.read_info()
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("data, message", [
    ({"correct": {"size_min": "big"}}, "correct.size_min must be a finite number"),
    ({"correct": {"track_age": 2.5}}, "correct.track_age must be a whole number"),
    ({"correct": {"track_age": True}}, "correct.track_age must be a whole number"),
    ({"sfm": {"fruit_focused": 1}}, "sfm.fruit_focused must be true or false"),
    ({"correct": {"depth_rule": "median"}}, "correct.depth_rule must be one of"),
    ({"correct": {"size_min": 5, "size_max": 4}}, "correct.size_max: must be greater than size_min"),
    ({"track": {"klt_window": 20}}, "track.klt_window: must be an odd number"),
    ({"input": {"frame_step": 0}}, "input.frame_step: must be >= 1"),
    ({"segment": []}, "segment must be an object"),
])
def test_bad_values_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        PipelineConfig.from_dict(data)


def test_int_given_for_float_is_accepted_and_null_means_auto():
    config = PipelineConfig.from_dict({"correct": {"depth_factor": 2, "track_age": None}})
    assert config.correct.depth_factor == 2.0 and isinstance(config.correct.depth_factor, float)
    assert config.correct.track_age is None


def test_bad_json_file_names_file_and_line(tmp_path):
    path = tmp_path / "c.json"
    path.write_text('{\n "correct": {\n  "size_min": ,\n }\n}')
    with pytest.raises(ConfigError, match=r"c\.json: not valid JSON \(line 3"):
        PipelineConfig.from_json(path)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        PipelineConfig.from_json(tmp_path / "nope.json")


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ConfigError, match="known presets: default, fast"):
        preset("turbo")


def test_fingerprint_depends_only_on_named_sections():
    base = PipelineConfig()
    changed = dataclasses.replace(base, correct=CorrectConfig(size_min=0.3))
    assert base.fingerprint("segment", "track") == changed.fingerprint("segment", "track")
    assert base.fingerprint("correct") != changed.fingerprint("correct")
    assert base.fingerprint() != changed.fingerprint()


def test_json_is_stable_and_sorted():
    text = PipelineConfig().to_json()
    assert list(json.loads(text)) == sorted(json.loads(text))
    assert text == PipelineConfig().to_json()


def test_sift_first_octave_follows_the_image_size_unless_set():
    from fruitapp.core.config import SfmConfig
    from fruitapp.sfm.colmap import first_octave_for

    assert SfmConfig().sift_first_octave is None
    assert first_octave_for(1280) == 0 and first_octave_for(960) == 0
    assert first_octave_for(400) == -1
    assert first_octave_for(1280, max_image_size=640) == -1  # SIFT sees the resized image
    with pytest.raises(ValueError, match="sfm.sift_first_octave"):
        SfmConfig(sift_first_octave=5)


def test_a_number_too_large_for_a_float_is_a_named_error():
    # found by tests/test_fuzz_readers.py: a 400-digit integer raised OverflowError
    with pytest.raises(ConfigError, match="segment.threshold: 9+... is too large a number"):
        PipelineConfig.from_json('{"segment": {"threshold": ' + "9" * 400 + "}}")


def test_harvest_section_checks_its_numbers():
    from fruitapp.core.config import HarvestConfig

    assert not HarvestConfig().has_scale and HarvestConfig(fruit_diameter_mm=75).has_scale
    for bad in ({"fruit_diameter_mm": -1}, {"camera_distance_m": 0}, {"density_g_cm3": 40}, {"class_width_mm": 0},
                {"fruit_diameter_mm": float("nan")}):
        with pytest.raises(ConfigError, match="harvest."):
            HarvestConfig(**bad)
    assert PipelineConfig.from_json('{"harvest": {"fruit_diameter_mm": 72.5}}').harvest.fruit_diameter_mm == 72.5
