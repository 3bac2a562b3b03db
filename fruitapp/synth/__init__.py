"""Synthetic orchard sequences with exact truth (counts, 3D fruit, per-frame boxes and camera poses):
the scene and its presets (scene), the renderer (render), the dataset folders it writes (dataset),
and sequences whose first frames mislead the inference scale (starts).

Modules: scene, render, dataset, starts.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "dataset": ("PER_SEQUENCE_TRUTH_FILE", "ROW_NAME", "read_poses", "read_truth", "render_dataset",
        "render_row_dataset", "render_tree"),
    "scene": ("PRESETS", "SynthPreset", "fruit_textures", "preset"),
    "starts": ("STARTS", "copy_with_start"),
})
