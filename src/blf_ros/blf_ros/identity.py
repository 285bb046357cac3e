"""Run identity without rclpy (the launcher validates its environment before it loads rcl).

A run id R (1..RUN_ID_MAX) names one swarm run: lockstep messages carry it in
their ``run_id`` field, status and fault strings start with ``run R:``.
"""

import re
import secrets

LAUNCHER_PID = "BLF_LAUNCHER_PID"
"""Environment variable blf-launch sets for its children: its own pid."""

RUN_ID_MAX = 2**32 - 1
_TAG = re.compile(r"run (\d{1,10}): (.*)", re.DOTALL)


def new_run_id():
    """A random run id, 1..RUN_ID_MAX (0 means "not given")."""
    return 1 + secrets.randbelow(RUN_ID_MAX)


def tag(run_id, text):
    """A status or fault string of run *run_id*."""
    return f"run {run_id}: {text}"


def untag(data):
    """(run id, text) of a status or fault string; (None, data) if it carries no run id."""
    m = _TAG.fullmatch(data)
    return (int(m.group(1)), m.group(2)) if m else (None, data)
