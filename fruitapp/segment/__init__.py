"""Fruit segmentation: the FCN, label import, training, and probability map -> blobs."""
