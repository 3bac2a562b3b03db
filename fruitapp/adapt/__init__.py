"""Adapting the detector to a new orchard: a dataset's own labels and models (labelstore), and
frames to label, the model's guesses and the fine-tune on the labels (tuning).

Modules: labelstore, tuning.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "labelstore": ("SHIPPED_CHOICES", "choose_model", "chosen_model", "dataset_models", "labelled_frames",
        "model_label", "read_frame_labels", "save_frame_labels", "with_dataset_model"),
    "tuning": ("FineTuneJob", "LabelSession", "MIN_LABELLED_FRAMES", "fine_tune_dataset", "result_html"),
})
