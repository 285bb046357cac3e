"""Shared test set-up.

The folders mirror the packages: core/ (blf_core, no ROS process), ros/ (the ROS
packages: nodes, messages, bags, networks), studies/ (blf-tune, blf-sweep,
blf-robustness), system/ (the commands, packaging, set-up and documentation as a
user meets them). Each test gets its folder's marker (``-m core`` and so on);
``slow`` marks what takes more than ~4 s here (the fast loop, ``scripts/test.sh
--fast``, leaves it out); ``ros`` marks every test that starts rclpy processes.

Every test session reserves its own ROS_DOMAIN_ID with ament's
``domain_coordinator`` (a held TCP port per id, so parallel sessions on one
machine never share a domain) and forces LOCALHOST discovery, before any
rclpy process is started; subprocesses inherit both.
"""

import os
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # helpers.py, proc.py
from helpers import ROOT  # noqa: E402

_domain_ctx = None


MARKERS = {
    "core": "test/core, blf_core without a ROS process (set by test/conftest.py)",
    "ros": "test/ros, the ROS packages; elsewhere set by hand on a test that starts rclpy processes",
    "studies": "test/studies, blf-tune, blf-sweep, blf-robustness (set by test/conftest.py)",
    "system": "test/system, the commands, packaging and documentation as a user meets them",
    "slow": "takes more than ~4 s on a 2-core machine (left out by scripts/test.sh --fast)",
}
"""The suite's markers, declared here for every way of running it (pytest.ini at the root, the
packages' pytest.ini that colcon test uses)."""


def pytest_configure(config):
    global _domain_ctx
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")
    import domain_coordinator

    _domain_ctx = domain_coordinator.domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(_domain_ctx.__enter__())
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)


def pytest_unconfigure(config):
    if _domain_ctx is not None:
        _domain_ctx.__exit__(None, None, None)


def pytest_report_header(config):
    return (
        f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}"
    )


FOLDERS = ("core", "ros", "studies", "system")


def pytest_collection_modifyitems(config, items):
    """Mark each test with its folder's name (pytest.ini declares them)."""
    here = pathlib.Path(__file__).resolve().parent
    for item in items:
        rel = pathlib.Path(str(item.fspath)).resolve().relative_to(here)
        if rel.parts[0] in FOLDERS:
            item.add_marker(rel.parts[0])


@pytest.fixture
def root():
    return ROOT
