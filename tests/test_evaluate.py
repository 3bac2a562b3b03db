import pytest

from fruitapp.evaluate import count_metrics, summarize
from fruitapp.types import TreeResult


@pytest.mark.parametrize("estimates, truth, l1, mean, std", [
    # hand-worked: errors +10% and -10% -> mean 0, sample std sqrt(200)
    ({"a": 110, "b": 90}, {"a": 100, "b": 100}, 20, 0.0, 200 ** 0.5),
    # one tree: no standard deviation
    ({"a": 12}, {"a": 10}, 2, 20.0, None),
    # trees without truth are not scored
    ({"a": 10, "b": 99}, {"a": 10}, 0, 0.0, None),
    # a tree with zero truth counts in L1 but not in the relative error
    ({"a": 3, "b": 5}, {"a": 0, "b": 4}, 4, 25.0, None),
])
def test_count_metrics(estimates, truth, l1, mean, std):
    m = count_metrics(estimates, truth)
    assert m.l1 == l1
    assert m.error_mean_pct == pytest.approx(mean)
    assert (m.error_std_pct is None) == (std is None)
    if std is not None:
        assert m.error_std_pct == pytest.approx(std)


def test_paper_table_totals_sign_convention():
    # The paper's oranges before correction: 4049 counted vs 3456 true is an over-count (+).
    m = count_metrics({"all": 4049}, {"all": 3456})
    assert m.error_mean_pct == pytest.approx(17.2, abs=0.1)


def test_summarize_before_and_after():
    results = [TreeResult("a", uncorrected=12, corrected=10, ground_truth=10),
               TreeResult("b", uncorrected=9, corrected=9, ground_truth=None, note="SfM failed")]
    s = summarize(results)
    assert s["trees"] == 2 and s["trees_with_ground_truth"] == 1
    assert s["uncorrected"]["l1"] == 2 and s["corrected"]["l1"] == 0
    assert s["notes"] == {"b": "SfM failed"}
