"""fruitapp: count fruit in orchard video (Liu et al., "Robust Fruit Counting: Combining Deep
Learning, Tracking, and Structure from Motion").

Stages: segment (FCN) -> track (KLT + Kalman + Hungarian) -> sfm (pycolmap) -> correct (size,
depth, duplicates). Everything logs through the ``fruitapp`` logger.
"""

import logging

__version__ = "0.1.0"

logger = logging.getLogger("fruitapp")
logger.addHandler(logging.NullHandler())

from .core.config import PRESETS, CorrectConfig, InputConfig, PipelineConfig, SegmentConfig, SfmConfig, TrackConfig, preset  # noqa: E402
from .core.errors import ConfigError, FruitappError, InputError, RunCancelled, RunFolderError  # noqa: E402
from .core.types import (  # noqa: E402
    CameraIntrinsics,
    Correction,
    Detections,
    Landmarks,
    Reason,
    SequenceDetections,
    SequenceTracks,
    Track,
    TrackState,
    TreeResult,
)

__all__ = [
    "__version__", "logger", "PRESETS", "preset", "PipelineConfig", "InputConfig", "SegmentConfig", "TrackConfig",
    "SfmConfig", "CorrectConfig", "FruitappError", "ConfigError", "InputError", "RunFolderError",
    "RunCancelled", "CameraIntrinsics", "Detections", "SequenceDetections", "Track",
    "TrackState", "SequenceTracks", "Landmarks", "Correction", "Reason", "TreeResult",
]
