"""Synthetic orchard sequences with exact truth (counts, 3D fruit, per-frame boxes and camera poses)."""

from fruitapp.synth.dataset import read_poses, render_dataset, render_row_dataset, render_tree
from fruitapp.synth.scene import PRESETS, SynthPreset, preset

__all__ = ["PRESETS", "SynthPreset", "preset", "read_poses", "render_dataset", "render_row_dataset", "render_tree"]
