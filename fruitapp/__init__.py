"""fruitapp: count fruit in orchard video (Liu et al., "Robust Fruit Counting: Combining Deep
Learning, Tracking, and Structure from Motion").

Stages: segment (FCN) -> track (KLT + Kalman + Hungarian) -> sfm (pycolmap) -> correct (size,
depth, duplicates). Everything logs through the ``fruitapp`` logger.
"""

import logging

__version__ = "0.1.0"

logger = logging.getLogger("fruitapp")
logger.addHandler(logging.NullHandler())

from .core.face import public_face  # noqa: E402

__all__, __getattr__ = public_face(__name__, {
    "core.config": ("PRESETS", "CorrectConfig", "HarvestConfig", "InputConfig", "PipelineConfig", "SegmentConfig",
                    "SfmConfig", "TrackConfig", "preset"),
    "core.errors": ("ConfigError", "FruitappError", "InputError", "RunCancelled", "RunFolderError"),
    "core.types": ("CameraIntrinsics", "Correction", "Detections", "Fate", "Landmarks", "Reason", "SequenceDetections",
                   "SequenceTracks", "Track", "TrackFate", "TrackState", "TreeResult"),
    "run.pipeline": ("count_dataset", "recount"),
    "run.session": ("LoadedRun",),
    "views.exports": ("export_run",),
})
__all__ += ["__version__", "logger"]
"""What a user of the library imports: ``from fruitapp import count_dataset, recount, LoadedRun, PipelineConfig``.
Each name loads its module when first used, so ``import fruitapp`` stays light."""
