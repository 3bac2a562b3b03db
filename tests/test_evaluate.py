import numpy as np
import pytest

from fruitapp.core.types import TreeResult
from fruitapp.metrics.counts import count_metrics, summarize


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
    assert s["counted"] == {"uncorrected": 21, "corrected": 19}  # every tree, with truth or without
    assert s["corrected"]["total"] == 10  # the metrics score the trees with truth


def test_the_terminal_summary_gives_an_orchard_without_truth_its_count():
    from fruitapp.metrics.tables import summary_text

    alone = summary_text(summarize([TreeResult("a", uncorrected=91, corrected=71),
                                    TreeResult("b", uncorrected=64, corrected=43)]))
    assert "counted: 114 fruit (uncorrected 155)" in alone and "total 0" not in alone
    mixed = summary_text(summarize([TreeResult("a", uncorrected=12, corrected=10, ground_truth=11),
                                    TreeResult("b", uncorrected=9, corrected=9)]))
    assert "counted: 19 fruit" in mixed and "total 10 / truth 11 on 1 tree with ground truth" in mixed
    scored = summary_text(summarize([TreeResult("a", uncorrected=12, corrected=10, ground_truth=11)]))
    assert "counted" not in scored and "corrected: total 10 / truth 11, L1 1" in scored


from fruitapp.geometry.boxes import box_iou
from fruitapp.metrics.detection import DetectionMetrics, detection_matches, match_detections  # noqa: E402


def test_center_rule_uses_each_box_once():
    truth = [[0, 0, 10, 10], [20, 0, 30, 10]]
    # two detections inside box 0, one inside box 1, one outside everything
    centers = [[5, 5], [6, 6], [25, 5], [50, 50]]
    boxes = [[0, 0, 10, 10], [1, 1, 11, 11], [20, 0, 30, 10], [45, 45, 55, 55]]
    m = match_detections(centers, boxes, [0.9, 0.8, 0.7, 0.6], truth)
    assert (m.true_positives, m.false_positives, m.false_negatives) == (2, 2, 0)
    assert m.precision == 0.5 and m.recall == 1.0 and m.f1 == 2 * 0.5 / 1.5
    # which box each one took: the higher score first, then the nearest box centre
    assert detection_matches(centers, boxes, [0.9, 0.8, 0.7, 0.6], truth).tolist() == [0, -1, 1, -1]
    assert detection_matches(centers, boxes, [0.1, 0.8, 0.7, 0.6], truth).tolist() == [-1, 0, 1, -1]


def test_iou_rule_needs_half_overlap():
    truth = [[0, 0, 10, 10]]
    m = match_detections([[5, 5]], [[5, 0, 15, 10]], [1.0], truth, rule="iou")  # IoU 50/150
    assert m.true_positives == 0
    m = match_detections([[5, 5]], [[1, 0, 11, 10]], [1.0], truth, rule="iou")  # IoU 90/110
    assert m.true_positives == 1


def test_empty_cases_and_sums():
    assert match_detections(np.zeros((0, 2)), np.zeros((0, 4)), [], [[0, 0, 1, 1]]).false_negatives == 1
    assert match_detections([[1, 1]], [[0, 0, 2, 2]], [1], np.zeros((0, 4))).false_positives == 1
    total = DetectionMetrics(1, 2, 3) + DetectionMetrics(1, 0, 0)
    assert (total.true_positives, total.false_positives, total.false_negatives) == (2, 2, 3)
    assert DetectionMetrics(0, 0, 0).f1 == 0.0


def test_box_iou_table():
    iou = box_iou([[0, 0, 2, 2]], [[1, 1, 3, 3], [0, 0, 2, 2], [5, 5, 6, 6]])
    assert iou.tolist() == [[1 / 7, 1.0, 0.0]]


def test_pixel_iou():
    from fruitapp.metrics.detection import pixel_iou

    a = np.zeros((4, 4)); a[:2] = 1
    b = np.zeros((4, 4)); b[1:3] = 1
    assert pixel_iou(a, b) == 4 / 12
    assert pixel_iou(np.zeros((2, 2)), np.zeros((2, 2))) == 1.0
    with pytest.raises(ValueError, match="mask shapes differ"):
        pixel_iou(a, np.zeros((3, 3)))
