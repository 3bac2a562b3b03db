"""Tracking fruit blobs across frames: KLT optical flow, a Kalman filter (filterpy) per fruit and
Hungarian assignment (scipy) with the paper's cost.

Modules: tracker, refind (a lost fruit found again: the later tracks that start where it would be).
"""
