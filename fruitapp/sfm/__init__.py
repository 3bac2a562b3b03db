"""Structure from motion and the fruit in 3D: pycolmap (colmap) on the paper's fruit-focused images (sequence,
fruitfocus), long passes in chunks merged into one frame (chunks, merge), SfM on KLT points (klt),
keyframes and the frames between registered to them (keyframes, register), each track's 3D
centre, depth and size (landmarks), and the landmarks carried back into the frames to track each
fruit in 3D (aided).

Modules: colmap, sequence, fruitfocus, merge, chunks, klt, register, keyframes, landmarks, aided.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "aided": ("aided_tracks",),
    "colmap": ("CachedSfm", "ColmapOptions", "SfmResult", "colmap_options", "model_image_name", "reconstruct"),
    "fruitfocus": ("background_colour", "fruit_focused", "fruit_mask"),
    "keyframes": ("interpolate_poses", "reconstruct_keyframes"),
    "landmarks": ("MIN_POINTS", "localize", "points_on_fruit", "robust_mean", "triangulate"),
    "merge": ("centres", "similarity_between"),
    "register": ("register_between",),
})
