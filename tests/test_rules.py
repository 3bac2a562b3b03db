"""Each counting rule is defined once (core.rules) and every place that names one reads that
definition: a field added to CorrectConfig without its Rule, or a Rule one of them leaves out, fails here."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import html
import re
import string

import pytest

from fruitapp.core.config import CorrectConfig, PipelineConfig
from fruitapp.core.rules import BY_NAME, COLUMNS, FIT_GRID, RULES, column_values, rules_phrase

FIELDS = [f.name for f in dataclasses.fields(CorrectConfig)]
CHANGED = {"track_age": 7, "track_age_fraction": 0.2, "size_min": 0.55, "size_max": 3.5, "depth_factor": 1.7,
           "depth_rule": "paper", "duplicate_distance": 1.25, "duplicate_reprojection": 0.45, "merge_tracks": False,
           "refind_gap": 9, "refind_reach": 2.5, "together_extent": 1.1, "separate_distance": 2.0}
"""A value other than the default for every rule (a new rule must add one)."""


def test_every_field_of_the_config_is_a_rule_and_every_rule_a_field():
    assert [r.name for r in RULES] == FIELDS
    assert sorted(CHANGED) == sorted(FIELDS)
    for rule in RULES:
        assert rule.words and rule.short and rule.tip, rule.name
        assert (rule.low is None) == (rule.high is None), rule.name
        assert all(rule.low <= v <= rule.high for v in rule.fit), rule.name  # the fit stays in the page's range
        assert CHANGED[rule.name] != rule.default


def test_counts_csv_has_a_column_for_every_rule_and_its_value():
    from fruitapp.metrics.tables import COUNT_COLUMNS, counts_csv_text

    correct = CorrectConfig(**CHANGED)
    header = counts_csv_text([], correct).splitlines()[0].split(",")
    assert header == list(COUNT_COLUMNS) and all(c in header for c in COLUMNS)
    for rule in RULES:  # the automatic age's share is said in rule_track_age's column ("auto 0.1")
        assert f"rule_{rule.name}" in COLUMNS or rule.name == "track_age_fraction"
    values = dict(zip(COLUMNS, column_values(correct)))
    assert values["rule_refind_gap"] == 9 and values["rule_refind_reach"] == 2.5 and values["rule_merge_tracks"] == "no"
    assert column_values(CorrectConfig())[0] == "auto 0.1"


def test_every_rule_has_a_flag_that_sets_it():
    from fruitapp.cli import build_parser
    from fruitapp.cli.options import config_from_args

    parser = build_parser()
    argv = ["recount", "RUN"]
    for rule in RULES:
        value = CHANGED[rule.name]
        argv += [rule.flag, "yes" if value is True else "no" if value is False else str(value)]
    config = config_from_args(parser.parse_args(argv), PipelineConfig())
    assert config.correct == CorrectConfig(**CHANGED)
    with contextlib.redirect_stdout(None):
        help_text = parser._subparsers._group_actions[0].choices["recount"].format_help()
    for rule in RULES:
        assert rule.flag in help_text, rule.name


def test_the_provenance_phrase_says_every_rule():
    named = {rule.name for rule in RULES if rule.phrase is not None}
    for rule in RULES:
        if rule.phrase is None:
            fields = {f.removesuffix("_said") for p in (r.phrase for r in RULES) if p
                      for _, f, _, _ in string.Formatter().parse(p) if f}
            assert rule.name in fields or rule.name in ("track_age", "track_age_fraction"), rule.name
    assert named
    text = rules_phrase(CorrectConfig(**{**CHANGED, "merge_tracks": True}))
    for value in ("7 frames", "0.55-3.5", "1.7 x the mean distance of all fruit", "1.25", "0.45", "9 frames", "2.5",
                  "1.1"):
        assert value in text, value


def test_the_fit_searches_only_rules_within_their_ranges():
    assert set(FIT_GRID) <= set(BY_NAME)
    from fruitapp.count import fit
    assert fit.FIT_GRID is FIT_GRID


def test_the_rules_panel_has_a_widget_for_every_rule():
    pytest.importorskip("ipywidgets")
    from fruitapp.app.rulespanel import ThresholdPanel

    class Board:
        is_quiet = True
        controller = type("Counted", (), {"views": {}})()

        def quiet(self):
            return contextlib.nullcontext()

        def recount(self, **changes):
            raise AssertionError("quiet")

    panel = ThresholdPanel(Board())
    panel.show(CorrectConfig(**CHANGED))
    assert panel.values() == CHANGED

    def texts(widget):
        own = [re.sub(r"<[^>]+>", " ", widget.value)] if type(widget).__name__ == "HTML" else []
        return own + [t for child in getattr(widget, "children", ()) for t in texts(child)]

    labels = html.unescape(" ".join(t for row in panel.rows for t in texts(row)))
    for rule in RULES:
        assert rule.words in labels or rule.name in ("size_min", "size_max", "merge_tracks"), rule.name
    assert panel.merge_tracks.description == BY_NAME["merge_tracks"].short


def test_the_report_and_the_spreadsheet_give_every_rule_in_words(tmp_path, rendered_orchard, counted_orchard):
    from openpyxl import load_workbook

    from tests.test_controller import _counted

    controller, _ = _counted(tmp_path, rendered_orchard, counted_orchard)
    controller.recount(**{k: v for k, v in CHANGED.items() if k != "track_age_fraction"})
    exported = controller.export()
    report = html.unescape(exported.report.read_text())
    sheet = load_workbook(exported.spreadsheet)["Rules"]
    words = {row[0]: row[1] for row in sheet.iter_rows(values_only=True)}
    for rule in RULES:
        assert rule.words in report, rule.name
        assert rule.words in words, rule.name
    assert words[BY_NAME["refind_gap"].words] == 9 and words[BY_NAME["depth_rule"].words] == BY_NAME["depth_rule"].said("paper")
    rows = list(csv.DictReader(exported.counts.open()))
    assert rows[0]["rule_refind_reach"] == "2.5" and rows[0]["rule_track_age"] == "7"
