"""Every figure says what made it: the Counts tab's line names the model, speed, rules and time of the
count shown, and the change since the count before; history.json keeps the last counts."""

from __future__ import annotations

import dataclasses

from fruitapp.core.config import CorrectConfig, PipelineConfig
from fruitapp.run.runfolder import HISTORY_LENGTH, RunFolder
from fruitapp.views.provenance import provenance_html
from tests.test_controller import _counted


def _entry(corrected: int, model: str | None, when: str) -> dict:
    config = PipelineConfig().to_dict()
    config["segment"]["model"] = model
    return {"finished": when, "corrected": corrected, "uncorrected": corrected + 30, "trees": 3, "config": config}


def test_the_line_names_model_speed_rules_and_the_change_since_the_count_before():
    history = [_entry(237, None, "2026-12-22T05:10:00+0000"), _entry(205, "/data/models/finetuned-1.pt", "2026-12-22T05:40:00+0000")]
    text = provenance_html(history, "/data/models/finetuned-1.pt", "Accurate (3D model from every frame)", CorrectConfig(), 205)
    assert "Counted 2026-12-22 05:40 with the model finetuned-1.pt, speed Accurate (3D model from every frame)" in text
    assert "seen in at least an automatic number of frames, size 0.4-4 x the average" in text
    chosen = provenance_html(history, None, None, CorrectConfig(), 205, (3, 3, 3))
    assert "seen in at least 3 frames (chosen automatically), size" in chosen
    assert "at least 2-4 frames (chosen for each tree)" in provenance_html(history, None, None, CorrectConfig(), 205, (2, 4))
    assert "The count before (2026-12-22 05:10, the shipped fast model): 237 fruit -&gt; this count 205 (-32, from the model)." in text
    assert "At the rules set now" not in text
    moved = provenance_html(history, None, None, dataclasses.replace(CorrectConfig(), size_min=1.0), 180)
    assert "At the rules set now: 180 fruit." in moved and "a speed set in its config" in moved


def test_each_count_is_recorded_and_the_history_stays_short(tmp_path):
    run = RunFolder(tmp_path / "run")
    for _i in range(HISTORY_LENGTH + 5):
        run.record_count([], PipelineConfig())
    history = run.read_history()
    assert len(history) == HISTORY_LENGTH and history[-1]["corrected"] == 0
    (tmp_path / "run" / "history.json").write_text("[" * 50_000)
    assert run.read_history() == []  # damaged: no line of history, never an error


def test_the_counts_tab_says_what_made_its_numbers(tmp_path, rendered_orchard, counted_orchard):
    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    text = controller.provenance_html()
    total = sum(v.result.corrected for v in controller.views.values())
    assert text.startswith("<p class='provenance") and "with the shipped fast model, speed Accurate" in text
    assert "At the rules set now" not in text
    controller.recount(size_min=2.5)
    assert f"At the rules set now: {sum(v.result.corrected for v in controller.views.values())} fruit" in \
        controller.provenance_html() and total


def test_the_change_since_the_count_before_compares_like_with_like_and_names_what_changed():
    old = _entry(225, None, "2026-12-22T05:10:00+0000")
    new = _entry(174, "/data/models/finetuned-1.pt", "2026-12-22T05:40:00+0000")
    new["config"]["correct"]["size_min"] = 0.6
    mixed = provenance_html([old, new], "/data/models/finetuned-1.pt", None, CorrectConfig(size_min=0.6), 174)
    assert "225 fruit -&gt; this count 174 (-51, from the model and the rules)" in mixed
    # the page knew the count before's total at the new rules: the model's own effect
    new["before_at_these_rules"] = 257
    fair = provenance_html([old, new], "/data/models/finetuned-1.pt", None, CorrectConfig(size_min=0.6), 174)
    assert "257 fruit at this count&#x27;s rules -&gt; this count 174 (-83, from the model)" in fair
    same = _entry(225, None, "2026-12-22T06:00:00+0000")
    assert "(no change)" in provenance_html([old, same], None, None, CorrectConfig(), 225)


def test_a_count_from_the_page_records_the_count_before_at_its_rules(tmp_path, rendered_orchard, counted_orchard):
    from tests.test_controller import _counted

    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    before = sum(v.result.corrected for v in controller.recount(size_min=0.6).values())
    assert controller.start_run(wait=True)
    assert controller.loaded.run.read_history()[-1]["before_at_these_rules"] == before
    assert "at this count's rules" in controller.provenance_html().replace("&#x27;", "'")
