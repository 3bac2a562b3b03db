"""Structure from motion and the fruit in 3D: pycolmap (colmap) on the paper's fruit-focused images (sequence,
fruitfocus), long passes in chunks merged into one frame (chunks, merge), SfM on KLT points (klt),
keyframes and the frames between registered to them (keyframes, register), and each track's 3D
centre, depth and size (landmarks).

Modules: colmap, sequence, fruitfocus, merge, chunks, klt, register, keyframes, landmarks.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "colmap": ("CachedSfm", "ColmapOptions", "SfmResult", "colmap_options", "model_image_name", "reconstruct"),
    "fruitfocus": ("background_colour", "fruit_focused", "fruit_mask"),
    "keyframes": ("interpolate_poses", "reconstruct_keyframes"),
    "landmarks": ("MIN_POINTS", "localize", "points_on_fruit", "robust_mean", "triangulate"),
    "merge": ("centres", "similarity_between"),
    "register": ("register_between",),
})
