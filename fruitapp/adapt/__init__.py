"""Adapting the detector to a new orchard: a dataset's own labels and models (labelstore), and
frames to label, the model's guesses and the fine-tune on the labels (tuning).

Modules: labelstore, tuning.
"""
