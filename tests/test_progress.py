"""The run's clock: elapsed time and the estimate of the time left."""

from fruitapp.core.progress import STAGE_SHARE, ProgressEvent, RunClock, clock_text


def test_the_estimate_weights_each_stage_by_its_share_of_a_tree():
    now = [0.0]
    clock = RunClock(now=lambda: now[0])
    clock.update(ProgressEvent("trees", 0, 4))
    assert clock.remaining() is None and "estimating" in clock.text()
    clock.update(ProgressEvent("detections", 30, 30, tree="t1"))
    clock.update(ProgressEvent("tracks", 30, 30, tree="t1"))
    now[0] = 15.0                                    # detections and tracks: their share of a tree, of 4 trees
    front = (STAGE_SHARE["detections"] + STAGE_SHARE["tracks"]) / 4
    assert 0.05 < front < 0.25 and abs(clock.fraction() - front) < 1e-9
    assert abs(clock.remaining() - 15.0 * (1 - front) / front) < 1e-6
    clock.update(ProgressEvent("sfm", 3, 3, tree="t1"))
    clock.update(ProgressEvent("landmarks", 1, 1, tree="t1"))
    clock.update(ProgressEvent("trees", 1, 4))
    now[0] = 60.0                                    # one tree of four in a minute: three minutes left
    assert clock.fraction() == 0.25 and abs(clock.remaining() - 180.0) < 1e-6
    assert clock.text() == "1:00 elapsed, about 3:00 left"
    clock.update(ProgressEvent("trees", 4, 4))
    assert clock.remaining() == 0.0


def test_clock_text():
    assert clock_text(5) == "0:05" and clock_text(125.4) == "2:05" and clock_text(3725) == "1:02:05"


def test_two_trees_under_way_both_count_and_the_oldest_finishes_first():
    now = [0.0]
    clock = RunClock(now=lambda: now[0])
    clock.update(ProgressEvent("trees", 0, 3))
    for task in ("detections", "tracks"):
        clock.update(ProgressEvent(task, 30, 30, tree="t1"))
    clock.update(ProgressEvent("sfm", 1, 3, tree="t1"))          # t1's SfM behind t2's segmentation
    clock.update(ProgressEvent("detections", 15, 30, tree="t2"))
    t1 = STAGE_SHARE["detections"] + STAGE_SHARE["tracks"] + STAGE_SHARE["sfm"] / 3
    t2 = STAGE_SHARE["detections"] / 2
    assert abs(clock.fraction() - (t1 + t2) / 3) < 1e-9
    clock.update(ProgressEvent("trees", 1, 3))                   # t1 done: t2's half of its detections stays
    assert abs(clock.fraction() - (1 + t2) / 3) < 1e-9


def test_the_pipeline_stages_are_the_progress_display_s_stages():
    from fruitapp.core.progress import STAGE_NAMES
    from fruitapp.run.stages import DEFAULT_STAGES

    assert tuple(s.name for s in DEFAULT_STAGES) == STAGE_NAMES


def test_the_outer_bar_counts_sequences_where_a_row_holds_several_trees(tmp_path):
    import ipywidgets as w
    from conftest import write_sequence

    from fruitapp.app.panels import ProgressPanel
    from fruitapp.core.progress import ProgressEvent
    from fruitapp.inputs.datasets import open_dataset
    from fruitapp.run.pipeline import progress_unit

    row = write_sequence(tmp_path / "orchard" / "row", frames=6)
    (row / "trees.csv").write_text("tree,start_frame,end_frame\nt1,0,1\nt2,2,3\nt3,4,5\n")
    write_sequence(tmp_path / "orchard" / "alone", frames=3)
    sequences = open_dataset(tmp_path / "orchard").sequences
    assert progress_unit(sequences) == "sequence" and progress_unit([s for s in sequences if not s.is_row]) == "tree"
    panel = ProgressPanel(w.HTML(), lambda: False)
    panel.update(ProgressEvent("trees", 0, 2, unit="sequence"))
    assert panel.tree_progress.description == "Sequences 0/2"
    panel.done(4)  # a reopened run: every tree counted, and the number says so
    assert panel.tree_progress.description == "Trees 4/4" and panel.tree_progress.value == panel.tree_progress.max
