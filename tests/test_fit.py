"""Fitting the counting rules to the trees counted by hand, leave-one-tree-out."""

from __future__ import annotations

import dataclasses
import json

import pytest

from fruitapp.core.config import CorrectConfig
from fruitapp.core.errors import FruitappError
from fruitapp.core.types import TreeResult
from fruitapp.count.counting import TreeView
from fruitapp.count.fit import fit_rules

TRUTH = {"a": 100, "b": 80, "c": 120, "d": 60}


def counter(bias: dict[str, float] | None = None):
    """Counts that are right at size_min 0.5 and depth 1.8, off elsewhere (a tree may carry a bias)."""
    bias = bias or {}

    def count(rules: CorrectConfig) -> dict[str, TreeView]:
        factor = 1 + 1.5 * (rules.size_min - 0.5) - 0.4 * (rules.depth_factor - 1.8)
        return {t: TreeView(TreeResult(t, 2 * n, round(n * factor * (1 + bias.get(t, 0))), n), None, 3)
                for t, n in TRUTH.items()}
    return count


def test_the_fit_finds_the_rules_that_count_every_tree_and_says_what_it_changes():
    fit = fit_rules(counter(), CorrectConfig(), TRUTH)
    assert fit.best.size_min == 0.5 and fit.best.depth_factor == 1.8
    assert fit.held_out_l1 == fit.fitted_l1 == 0 and fit.current_l1 > 0
    assert set(fit.changes(CorrectConfig())) == {"size_min", "depth_factor"}
    assert fit.held_out == {t: (n, n) for t, n in TRUTH.items()}


def test_held_out_error_is_not_the_fitted_error_when_one_tree_disagrees():
    fit = fit_rules(counter({"d": 0.3}), CorrectConfig(), TRUTH)
    assert fit.held_out_l1 >= fit.fitted_l1 and fit.held_out["d"][0] != TRUTH["d"]


def test_rules_already_best_change_nothing():
    best = CorrectConfig(size_min=0.5, depth_factor=1.8)
    assert fit_rules(counter(), best, TRUTH).changes(best) == {}


def test_fewer_than_three_trees_counted_by_hand_is_a_named_error():
    with pytest.raises(FruitappError, match="at least 3 trees with ground truth; this dataset has 2"):
        fit_rules(counter(), CorrectConfig(), {"a": 100, "b": 80, "c": None})


def test_fit_from_the_dashboard_applies_only_on_confirm(tmp_path, rendered_orchard, counted_orchard, monkeypatch):
    from test_dashboard import _board_on

    import fruitapp.count.fit

    monkeypatch.setattr(fruitapp.count.fit, "MIN_TREES", 2)  # the small rendered orchard has two trees
    board = _board_on(tmp_path, rendered_orchard, counted_orchard)
    board.thresholds.size_range.value = (1.2, 4.0)              # rules that miss most fruit
    before = board.controller.correct
    board.fit_panel.fit(wait=True)
    text = board.fit_panel.result.value
    assert "Held-out error:" in text and "with the rules in use" in text
    assert board.controller.correct == before        # nothing applied yet
    proposal = board.fit_panel.proposal
    assert proposal is not None and proposal.held_out_l1 <= proposal.current_l1
    board.fit_panel.apply_button.click()
    applied = board.controller.correct
    assert dataclasses.replace(applied, track_age=None) == dataclasses.replace(proposal.best, track_age=None)
    assert board.thresholds.size_range.value == (proposal.best.size_min, proposal.best.size_max)
    l1 = sum(abs(v.result.corrected - v.result.ground_truth) for v in board.controller.views.values())
    assert l1 == proposal.fitted_l1
    board.export()                                   # the applied rules are the run's from now on
    saved = json.loads((board.controller.loaded.run.path / "config.json").read_text())["correct"]
    assert saved["size_min"] == proposal.best.size_min
