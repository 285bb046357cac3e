"""Shared test helpers: the repository's paths and the one reader of a record's tables.

Every test file imports from here (test/ is on sys.path, see conftest.py) rather than
computing its own ROOT or parsing a CSV of the record in its own way.
"""

import pathlib

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
"""The repository's root directory."""
CONFIG = ROOT / "config"
"""The shipped scenarios and topologies."""


def read_table(run_dir, name="timeseries.csv"):
    """The rows of one CSV table of a run record (timeseries.csv, ticks.csv, ...) as a 2-D float
    array, the header line skipped; a record of one row is still (1, columns)."""
    return np.loadtxt(pathlib.Path(run_dir) / name, delimiter=",", skiprows=1, ndmin=2)


def position_rmse(metrics):
    """The position RMSE of a run's metrics.json, the mean over its agents, m."""
    return metrics["rmse_position_m"]["mean"]
