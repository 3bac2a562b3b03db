"""Tracking fruit blobs across frames, behind one seam (methods: TrackConfig.method picks a tracker):
the paper's KLT optical flow, a Kalman filter (filterpy) per fruit and Hungarian assignment (scipy)
with its cost (tracker), ByteTrack from the trackers package on the same detections (bytetrack), and
a lost fruit found again: the later tracks that start where it would be (refind).

Modules: methods, tracker, bytetrack, refind.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "methods": ("track_with",),
    "refind": ("RefindCandidates", "refind_candidates"),
    "tracker": ("assign", "track_sequence"),
})
