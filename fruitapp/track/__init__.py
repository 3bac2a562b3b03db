"""Tracking fruit blobs across frames: KLT optical flow, a Kalman filter (filterpy) per fruit and
Hungarian assignment (scipy) with the paper's cost (tracker), and a lost fruit found again: the later
tracks that start where it would be (refind).

Modules: tracker, refind.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "refind": ("RefindCandidates", "refind_candidates"),
    "tracker": ("track_sequence",),
})
