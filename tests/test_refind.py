import numpy as np

from fruitapp.core.types import SequenceTracks, Track
from fruitapp.track.refind import image_motion, refind_candidates


def _track(track_id: int, frames, start, step, radius=5.0) -> Track:
    frames = np.asarray(frames)
    centres = np.asarray(start, float) + np.outer(frames - frames[0], step)
    boxes = np.hstack([centres - radius, centres + radius])
    return Track(track_id, frames, np.zeros(len(frames), np.int64), centres, boxes, np.full(len(frames), np.pi * radius ** 2))


def test_a_later_track_where_the_lost_fruit_would_be_is_near_and_one_elsewhere_is_far():
    lost = _track(0, [0, 1, 2, 3], (300, 100), (-10, 0))            # moving left at 10 px a frame
    again = _track(1, [6, 7], (300 - 60, 100), (-10, 0))            # frame 6: 3 frames on, 30 px on
    elsewhere = _track(2, [6, 7], (300 - 60, 200), (-10, 0))
    too_late = _track(3, [20, 21], (100, 100), (-10, 0))
    candidates = refind_candidates(SequenceTracks((lost, again, elsewhere, too_late), 22, 6.0), max_gap=6)
    found = {tuple(p): (g, r) for p, g, r in zip(candidates.pairs.tolist(), candidates.gaps, candidates.reaches)}
    assert set(found) == {(0, 1), (0, 2)}                              # frame 20 is past the gap
    assert found[(0, 1)] == (3, 0.0) and found[(0, 2)][1] == 100 / 5  # in the lost track's radii
    assert candidates.within(6, 1.5).tolist() == [True, False]
    assert np.allclose(candidates.area_ratios, 1.0)


def test_a_track_too_short_for_a_speed_moves_with_the_image():
    walkers = tuple(_track(i, range(10), (100 * i + 50, 50), (4, 0)) for i in range(3))
    blip = _track(9, [2], (100, 300), (0, 0))
    tracks = SequenceTracks(walkers + (blip, _track(10, [5], (112, 300), (0, 0))), 10, 6.0)
    assert np.allclose(image_motion(tracks)[:4], [[0, 0], [4, 0], [8, 0], [12, 0]])
    candidates = refind_candidates(tracks, max_gap=6)
    reach = dict(zip(map(tuple, candidates.pairs.tolist()), candidates.reaches))[(3, 4)]
    assert reach == 0.0                                                # 3 frames on at the image's 4 px a frame
