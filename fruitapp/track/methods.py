"""The seam between the tracking stage and its trackers: ``TrackConfig.method`` names one of
:data:`TRACKERS`, each a function (frames as grey images, detections, config, progress) ->
SequenceTracks, so a third tracker is a module and one line here."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from ..core.config import TrackConfig
from ..core.types import SequenceDetections, SequenceTracks
from .bytetrack import track_sequence_bytetrack
from .tracker import track_sequence

Tracker = Callable[[Iterable[np.ndarray], SequenceDetections, TrackConfig, "Callable[[int, int], None] | None"],
                   SequenceTracks]
TRACKERS: dict[str, Tracker] = {"paper": track_sequence, "bytetrack": track_sequence_bytetrack}


def track_with(grays: Iterable[np.ndarray], detections: SequenceDetections, config: TrackConfig,
               progress: Callable[[int, int], None] | None = None) -> SequenceTracks:
    """The sequence tracked by the tracker ``config.method`` names."""
    return TRACKERS[config.method](grays, detections, config, progress)
