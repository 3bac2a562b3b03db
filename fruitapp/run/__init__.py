"""Running the pipeline over a dataset: the stages and their cache (stages), the run folder
(runfolder) and its run.json (runinfo), a finished run in memory (session), count_dataset and
recount (pipeline), trees on Dask (batch), and whole-row videos cut into trees (split).

Modules: stages, runfolder, runinfo, session, pipeline, batch, split.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "batch": ("count_dataset_distributed", "count_trees"),
    "pipeline": ("WAIT_POLICY", "count_dataset", "overlap_pays", "recount", "wait_passively"),
    "runfolder": ("RunFolder",),
    "session": ("LoadedRun", "default_runs_dir", "run_dir_for"),
    "split": ("blob_areas_per_frame", "gaps_to_ranges", "near_row_counts", "read_ranges",
        "write_dataset_from_video", "write_trees_csv"),
    "stages": ("DEFAULT_STAGES", "FRUIT", "Pipeline", "SCALE_PROBE_FRAMES", "detection_summary"),
})
