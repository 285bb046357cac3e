"""The run record: what a run leaves on disk, written as it goes, and its metrics.

store    column schema, Recorder (crash-consistent writer), Record (reader), rebuild_metrics
metrics  the metrics of a record's table (RMSE, settling, margins, rotors)

May import control (the t = 0 check it records), scenario, model, kernels, params and errors;
not protocol and nothing above (engine, tools, studies).
"""
