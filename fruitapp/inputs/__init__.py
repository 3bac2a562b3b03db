"""What a user hands us: frame sources (image folders, videos) with their limits, camera.json,
sequences, rows (trees.csv), datasets and their tables (ground_truth.csv, calipers.csv), what binds
a run to its dataset (fingerprint), and a video's frame sizes read before decoding (videosize).

Modules: frames, datasets, fingerprint, videosize.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "datasets": ("CALIPERS_FILE", "Dataset", "GROUND_TRUTH_FILE", "POSITIONS_FILE", "Sequence", "TREES_FILE",
        "check_tree_name", "csv_rows", "is_sequence", "open_dataset", "read_calipers", "read_camera",
        "read_ground_truth", "table_number", "table_rows"),
    "fingerprint": ("SIDE_TABLES", "SequenceFingerprint", "find_sequence", "sequence_fingerprint",
        "table_fingerprints"),
    "frames": ("FrameTooLarge", "IMAGE_SUFFIXES", "MAX_FRAME_PIXELS", "VIDEO_SUFFIXES", "VideoSource",
        "image_files", "image_size", "read_image"),
})
