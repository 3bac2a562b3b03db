"""The run's clock: elapsed time and the estimate of the time left."""

from fruitapp.progress import STAGE_SHARE, ProgressEvent, RunClock, clock_text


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
