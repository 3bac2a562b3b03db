import json
import re
import subprocess
import sys

import numpy as np
import pytest

from fruitapp.cli import main

SUBCOMMANDS = ["count", "recount", "detect", "train", "synth", "export-tracks", "split", "evaluate", "app"]


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fruitapp.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_help_lists_every_subcommand():
    out = run_cli("--help")
    assert out.returncode == 0
    for name in SUBCOMMANDS:
        assert re.search(rf"^    {re.escape(name)}(\s|$)", out.stdout, re.M), name


@pytest.mark.parametrize("name", SUBCOMMANDS + ["config"])
def test_every_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([name, "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: fruitapp {name}") and len(text) > 200


def test_count_then_recount_from_cache(dataset, tmp_path, capsys, tiny_model):
    run = tmp_path / "run"
    assert main(["count", str(dataset), "--out", str(run), "-q", "--model", str(tiny_model)]) == 0
    for stage in ("detections", "tracks", "sfm", "landmarks"):
        assert (run / "trees" / "tree1" / f"{stage}.done.json").exists()
    rows = (run / "counts.csv").read_text().splitlines()
    assert rows[0].startswith("tree,uncorrected,corrected,ground_truth")
    # 64x48 frames give SfM nothing to work with: the tree keeps its uncorrected count and says why
    assert "failed" in rows[1] and "not corrected" in rows[1]
    summary = json.loads((run / "summary.json").read_text())
    assert "uncorrected" in summary and "corrected" in summary
    marker = (run / "trees" / "tree1" / "detections.done.json").stat().st_mtime_ns
    assert main(["recount", str(run), "--track-age", "1", "-q"]) == 0
    assert (run / "trees" / "tree1" / "detections.done.json").stat().st_mtime_ns == marker  # nothing re-run
    assert json.loads((run / "config.json").read_text())["correct"]["track_age"] == 1


def test_detect_writes_coco_results_and_overlays(tmp_path, tiny_model, capsys):
    from conftest import SAMPLE_TILES

    images = SAMPLE_TILES / "pear" / "images"
    assert main(["detect", str(images), "--out", str(tmp_path / "det"), "--model", str(tiny_model),
                 "--threshold", "0.5", "--overlays", "-q"]) == 0
    rows = json.loads((tmp_path / "det" / "detections.json").read_text())
    names = {p.name for p in images.iterdir()}
    for row in rows:
        assert row["image"] in names and len(row["bbox"]) == 4 and row["bbox"][2] > 0
        assert 0 <= row["score"] <= 1 and row["area"] > 0
        assert len(row["center"]) == 2 and row["radius"] == pytest.approx((row["area"] / np.pi) ** 0.5, abs=0.01)
    assert len(list((tmp_path / "det" / "overlays").iterdir())) == len(names)


@pytest.mark.parametrize("argv, message", [
    (["detect", "{tmp}/none", "--out", "{tmp}/o"], "image file or folder not found"),
    (["detect", "{tmp}", "--out", "{tmp}/o", "--model", "{tmp}/fake.pt"], "not a fruitapp model file"),
    (["detect", "{tmp}", "--out", "{tmp}/o", "--fruit-radius", "-1"], "segment.fruit_radius_px: must be >= 0"),
    (["detect", "{tmp}", "--out", "{tmp}/o", "--centre-threshold", "1.5"], "segment.centre_threshold: must be in (0, 1)"),
    pytest.param(["detect", "{tmp}", "--out", "{tmp}/o", "--device", "cuda"], "this torch sees no CUDA GPU",
                 marks=pytest.mark.skipif(_cuda(), reason="a GPU is here")),
    (["detect", "{tmp}", "--out", "{tmp}/o", "--fruit-by", "centres"], "needs a model with centre heads"),
    (["train", "--images", "{tmp}/none", "--labels", "{tmp}", "--out", "{tmp}/m.pt"], "images folder not found"),
    (["train", "--images", "{tmp}", "--labels", "{tmp}", "--out", "{tmp}/m.pt", "--model", "fast", "--encoder",
      "efficientnet-lite0"], "--encoder and --from-scratch are for a new model"),
])
def test_detect_and_train_bad_inputs(argv, message, tmp_path, capsys):
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "fake.pt").write_text("hello")
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o" / "detections.json").exists() and not (tmp_path / "m.pt").exists()


def test_train_fine_tunes_the_shipped_model_unless_told_to_start_from_scratch(tmp_path):
    import json

    from conftest import SAMPLE_TILES

    from fruitapp.segment.infer import SHIPPED_MODEL, load_model

    common = ["--images", str(SAMPLE_TILES / "pear" / "images"), "--labels", str(SAMPLE_TILES / "pear" / "labels"),
              "--epochs", "1", "--steps-per-epoch", "1", "--validation-fraction", "0", "-q"]
    assert main(["train", *common, "--out", str(tmp_path / "tuned.pt")]) == 0
    card = load_model(tmp_path / "tuned.pt").card
    assert card["trained_from"] == str(SHIPPED_MODEL) and card["settings"]["epochs"] == 1
    assert main(["train", *common, "--from-scratch", "--out", str(tmp_path / "new.pt")]) == 0
    assert load_model(tmp_path / "new.pt").card["trained_from"].startswith("scratch")
    assert json.dumps(card["settings"]["eval_scales"]) == "[1.0, 0.45]"  # tiles: also at a frame's fruit size


def test_train_command_fine_tunes_on_a_few_tiles(tmp_path, tiny_model, capsys):
    from conftest import SAMPLE_TILES

    out = tmp_path / "pear.pt"
    assert main(["train", "--images", str(SAMPLE_TILES / "pear" / "images"), "--labels",
                 str(SAMPLE_TILES / "pear" / "labels"), "--out", str(out), "--model", str(tiny_model),
                 "--epochs", "1", "--steps-per-epoch", "1", "-q"]) == 0
    assert out.is_file() and (tmp_path / "pear.pt.card.md").is_file()


def test_a_fine_tune_below_its_base_says_so_and_to_keep_the_base(tmp_path, tiny_model, capsys, monkeypatch):
    import shutil

    from conftest import SAMPLE_TILES

    import fruitapp.segment.train as training
    from fruitapp.metrics.detection import DetectionMetrics

    images, labels = tmp_path / "images", tmp_path / "labels"
    images.mkdir()
    labels.mkdir()
    for k in range(2):  # two tiles of the bundled tree, and the same two as a second tree held back to score on
        for stem in (f"DSC_1354_12kv2r3k_{k}", f"DSC_1_othertree_{k}"):
            shutil.copy(SAMPLE_TILES / "pear" / "images" / f"DSC_1354_12kv2r3k_{k}.jpg", images / f"{stem}.jpg")
            shutil.copy(SAMPLE_TILES / "pear" / "labels" / f"DSC_1354_12kv2r3k_{k}.txt", labels / f"{stem}.txt")
    monkeypatch.setattr(training, "base_f1", lambda model, held, config: 1.01)  # a score no fine-tune reaches
    # the calibration after training is not what this test is about, and the slowest part
    monkeypatch.setattr(training, "calibrate_threshold", lambda model, samples, scales: (0.5, {}))
    monkeypatch.setattr(training, "calibrate_fruit_radius",
                        lambda model, samples, threshold, centre_threshold=None: (14.0, {14.0: DetectionMetrics(0, 0, 0)}))
    out = tmp_path / "pear.pt"
    assert main(["train", "--images", str(images), "--labels", str(labels), "--out", str(out), "--model",
                 str(tiny_model), "--epochs", "1", "--steps-per-epoch", "1", "--validation-fraction", "0.5", "-q"]) == 0
    err = capsys.readouterr().err
    assert "the base model tiny.pt 1.010" in err and "Keep counting with the base model" in err, err
    assert "\n" not in err.strip()


@pytest.mark.parametrize("argv, message", [
    (["count", "{tmp}/missing", "--out", "{tmp}/run"], "dataset not found"),
    (["count", "{dataset}", "--out", "{tmp}/run", "--size-min", "5", "--size-max", "4"],
     "correct.size_max: must be greater than size_min"),
    (["count", "{dataset}", "--out", "{tmp}/run", "--config", "{tmp}/nope.json"], "cannot read config"),
    (["recount", "{tmp}/run"], "not a run folder"),
    (["evaluate", "{tmp}/run"], "cannot read counts"),
])
def test_bad_inputs_exit_2_with_a_message_naming_them(argv, message, dataset, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path, dataset=dataset) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"fruitapp {argv[0]}: error:") and message in err


def test_bad_track_age_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["recount", "run", "--track-age", "soon"])
    assert exit_info.value.code == 2
    assert "expected a whole number or 'auto'" in capsys.readouterr().err


def test_config_prints_a_preset_that_loads_back(tmp_path, capsys):
    assert main(["config", "--preset", "fast", "--out", str(tmp_path / "c.json")]) == 0
    from fruitapp.core.config import PipelineConfig, preset

    assert PipelineConfig.from_json(tmp_path / "c.json") == preset("fast")
    assert main(["config"]) == 0
    assert json.loads(capsys.readouterr().out.split("\n", 1)[1])["correct"]["size_max"] == 4.0


def test_evaluate_scores_counts_against_given_truth(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "counts.csv").write_text("tree,uncorrected,corrected,ground_truth\na,12,10,\nb,8,9,\n")
    (tmp_path / "gt.csv").write_text("tree,count\na,10\nb,10\n")
    assert main(["evaluate", str(run), "--ground-truth", str(tmp_path / "gt.csv"), "--json", "--write"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["uncorrected"]["l1"] == 4 and summary["corrected"]["l1"] == 1
    assert json.loads((run / "summary.json").read_text()) == summary
    assert "a,12,10,10" in (run / "counts.csv").read_text()


def test_count_and_recount_through_the_cli_with_a_working_pipeline(dataset, tmp_path, monkeypatch, capsys):
    import toy_pipeline

    import fruitapp.run.pipeline as pipeline

    monkeypatch.setattr(pipeline, "Pipeline", lambda: toy_pipeline.PIPELINE)
    run = tmp_path / "run"
    assert main(["count", str(dataset), "--out", str(run)]) == 0
    out = capsys.readouterr().out
    assert "tree1: 1 (uncorrected 1, truth 3)" in out and "L1 3" in out
    assert main(["recount", str(run), "--track-age", "4", "-q"]) == 0
    assert (run / "counts.csv").read_text().splitlines()[1:] == [
            "tree1,1,1,3,-66.7,0,0,0,0,0,,,,,,4,0.4,4.0,1.5,near_cluster,1.0,0.35,yes,6,1.5,1.4,0.0,",
            "tree2,0,0,2,-100.0,0,0,0,0,0,,,,,,4,0.4,4.0,1.5,near_cluster,1.0,0.35,yes,6,1.5,1.4,0.0,"]


def test_count_overlaps_trees_unless_told_not_to(dataset, tmp_path, monkeypatch, capsys):
    import toy_pipeline

    import fruitapp.run.batch as batch
    import fruitapp.run.pipeline as pipeline

    real, asked = pipeline.count_dataset, []

    def recording(*args, **kwargs):
        asked.append(kwargs["overlap"])
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "Pipeline", lambda: toy_pipeline.PIPELINE)
    monkeypatch.setattr(batch, "count_dataset", recording)  # what count_trees calls
    assert main(["count", str(dataset), "--out", str(tmp_path / "a"), "-q"]) == 0
    assert main(["count", str(dataset), "--out", str(tmp_path / "b"), "-q", "--overlap", "off"]) == 0
    assert asked == [True, False]
    assert (tmp_path / "a" / "counts.csv").read_text() == (tmp_path / "b" / "counts.csv").read_text()
