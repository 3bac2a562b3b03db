"""The data model and its plumbing, imported by every other layer: errors, progress events, the
configuration (one frozen dataclass per stage, the presets) and the counting rules defined once,
the typed data that flows between the stages (with the fates of tracks), the one writer of files
and the one rule for reading them, the servers' request rule, the one escaping rule for text shown,
image sizes read before decoding, JSON into dataclasses, and the packages' public faces.

Modules: errors, printable, progress, config, rules, types, atomic, files, imagesize, codedheaders, hosts, schema, face.
"""

from __future__ import annotations

from .face import public_face

__all__, __getattr__ = public_face(__name__, {
    "atomic": ("atomic_directory", "atomic_save_npz", "atomic_write_bytes", "atomic_write_json",
        "atomic_write_text", "load_npz", "npz_damage", "remove_stale_temporaries"),
    "codedheaders": ("BadHeader", "BitReader", "av1_sequence_size"),
    "config": ("CorrectConfig", "HarvestConfig", "PAPER_TRACK_AGE_FRACTION", "PRESETS", "PipelineConfig",
        "FruitConfig", "SegmentConfig", "SfmConfig", "TRACK_METHODS", "TrackConfig", "preset"),
    "errors": ("ConfigError", "FruitappError", "InputError", "RunCancelled", "RunFolderError"),
    "files": ("MAX_MODEL_BYTES", "check_npz", "check_torch_file", "inside", "is_regular", "open_lock", "present",
        "read_bytes", "read_text"),
    "hosts": ("LOOPBACK_NAMES", "MAP_PREFIX", "MAP_REGISTRY_ENV", "host_allowed", "map_address", "map_registered",
        "refusal", "register_map"),
    "imagesize": ("Declared", "UnknownSize", "declared_size", "declared_size_of_file"),
    "printable": ("is_printable", "printable"),
    "progress": ("ProgressCallback", "ProgressEvent", "RunClock", "SFM_CHUNKS_TASK", "STAGES", "STAGE_NAMES",
        "TqdmProgress", "clock_text", "iterate", "no_progress"),
    "rules": ("BY_NAME", "COLUMNS", "FIT_GRID", "RULES", "Rule", "column_values", "rules_phrase"),
    "schema": ("load", "load_fields"),
    "types": ("CameraIntrinsics", "Correction", "Detections", "Fate", "FruitTracks", "Landmarks", "Reason", "SequenceDetections",
        "SequenceTracks", "Track", "TrackFate", "TrackState", "TreeResult", "TruthFruit", "fruit_fate"),
})
