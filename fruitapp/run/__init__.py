"""Running the pipeline over a dataset: the stages and their cache (stages), the run folder
(runfolder), a finished run in memory (session), count_dataset and recount (pipeline), trees on Dask
(batch), and whole-row videos cut into trees (split).

Modules: stages, runfolder, session, pipeline, batch, split.
"""
