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
    array, the header line skipped, an empty cell as NaN; a record of one row is still
    (1, columns)."""
    return np.atleast_2d(np.genfromtxt(pathlib.Path(run_dir) / name, delimiter=",", skip_header=1))


def rows_on_disk(run_dir):
    """How many whole rows *run_dir*'s timeseries.csv holds now (after its header line); 0 if none."""
    path = pathlib.Path(run_dir) / "timeseries.csv"
    return max(path.read_bytes().count(b"\n") - 1, 0) if path.exists() else 0


def position_rmse(metrics):
    """The position RMSE of a run's metrics.json, the mean over its agents, m."""
    return metrics["rmse_position_m"]["mean"]


def launch_cmd(scenario, out, *extra, topology=None):
    """The command of ``blf-launch SCENARIO [TOPOLOGY] --out OUT`` on this session's ROS domain with
    a 2 s grace period, then *extra*."""
    import os
    import sys

    return [
        sys.executable,
        "-m",
        "blf_sim.launch",
        str(scenario),
        *([str(topology)] if topology else []),
        "--out",
        str(out),
        "--domain-id",
        os.environ["ROS_DOMAIN_ID"],
        "--grace",
        "2",
        *extra,
    ]
