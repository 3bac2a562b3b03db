"""A long training run survives an interruption: it goes on from its last finished epoch and ends with
the model an uninterrupted run makes; a checkpoint of another run is refused by name."""

import dataclasses

import pytest
import torch
from conftest import SAMPLE_TILES

from fruitapp.cli import main
from fruitapp.core.errors import InputError, RunCancelled
from fruitapp.segment.checkpoint import checkpoint_path, load_checkpoint
from fruitapp.segment.infer import load_model
from fruitapp.segment.labels import load_labelled_images
from fruitapp.segment.samples import load_samples
from fruitapp.segment.train import TrainConfig, train, train_to_file

CONFIG = TrainConfig(width=0.125, crop=64, batch_size=2, epochs=3, steps_per_epoch=2, eval_scales=(0.5,), threads=1,
                     validation_fraction=0.0)


@pytest.fixture(scope="module")
def items():
    return load_labelled_images(SAMPLE_TILES / "pear" / "images", SAMPLE_TILES / "pear" / "labels")


def _stop_in_epoch(epoch: int, steps_per_epoch: int):
    """should_stop that cancels at the first step of ``epoch`` (the epochs before it finished)."""
    asked = {"n": 0}

    def should_stop() -> bool:
        asked["n"] += 1
        return asked["n"] > (epoch - 1) * steps_per_epoch
    return should_stop


def test_an_interrupted_run_resumed_ends_with_the_uninterrupted_runs_model(items, tmp_path):
    samples = load_samples(items)
    whole = train(samples, CONFIG)
    checkpoint = tmp_path / "m.pt.checkpoint"
    with pytest.raises(RunCancelled):
        train(samples, CONFIG, checkpoint=checkpoint, should_stop=_stop_in_epoch(3, CONFIG.steps_per_epoch))
    made_with = torch.load(checkpoint, weights_only=True)["made_with"]
    assert load_checkpoint(checkpoint, made_with).epoch == 2
    seen = []
    resumed = train(samples, CONFIG, checkpoint=checkpoint, resume=True, progress=lambda e, n, row: seen.append(e))
    assert seen == [2, 3]  # the progress starts where the checkpoint stood
    assert [row["loss"] for row in resumed.card["history"]] == [row["loss"] for row in whole.card["history"]]
    for name, tensor in whole.model.state_dict().items():
        assert torch.equal(tensor, resumed.model.state_dict()[name]), name


def test_a_checkpoint_of_other_settings_or_images_is_refused_by_name(items, tmp_path):
    samples = load_samples(items)
    checkpoint = tmp_path / "m.pt.checkpoint"
    with pytest.raises(RunCancelled):
        train(samples, CONFIG, checkpoint=checkpoint, should_stop=_stop_in_epoch(2, CONFIG.steps_per_epoch))
    with pytest.raises(InputError, match="epochs 3 then, 5 now"):
        train(samples, dataclasses.replace(CONFIG, epochs=5), checkpoint=checkpoint, resume=True)
    with pytest.raises(InputError, match="labelled images then"):
        train(samples[:-1], CONFIG, checkpoint=checkpoint, resume=True)
    checkpoint.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable training checkpoint"):
        train(samples, CONFIG, checkpoint=checkpoint, resume=True)
    with pytest.raises(InputError, match="no checkpoint to resume"):
        train(samples, CONFIG, checkpoint=tmp_path / "none.checkpoint", resume=True)


def test_train_to_file_keeps_an_interrupted_runs_checkpoint_and_removes_it_when_done(items, tmp_path):
    out = tmp_path / "m.pt"
    checkpoint = checkpoint_path(out)
    checkpoint.write_bytes(b"left by an interrupted run")
    with pytest.raises(InputError, match="add --resume to go on from it, or delete it"):
        train_to_file(items, out, CONFIG)
    assert checkpoint.read_bytes() == b"left by an interrupted run" and not out.exists()  # nothing overwritten
    checkpoint.unlink()
    train_to_file(items, out, CONFIG)
    assert out.exists() and not checkpoint.exists()


def test_the_cli_resumes_with_resume(items, tmp_path, capsys):
    out = tmp_path / "m.pt"
    args = ["train", "--images", str(SAMPLE_TILES / "pear" / "images"), "--labels", str(SAMPLE_TILES / "pear" / "labels"),
            "--out", str(out), "--from-scratch", "--epochs", "2", "--steps-per-epoch", "1", "-q"]
    assert main(args + ["--resume"]) == 2
    assert "no checkpoint to resume" in capsys.readouterr().err
    assert main(args) == 0 and load_model(out).card["epochs_run"] == 2
