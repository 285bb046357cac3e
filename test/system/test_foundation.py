"""Foundation: messages, cross-process rclpy, bootstrap idempotency."""

import os
import pathlib
import shutil
import subprocess
import sys

import pytest

from proc import spawn, communicate, stop

from helpers import ROOT


def test_messages_import_and_fields():
    from blf_swarm_msgs.msg import AgentState, ConsensusState, AgentControl

    s = AgentState(step=3, agent_id=2)
    s.position = [1.0, 2.0, 3.0]
    assert list(s.position) == [1.0, 2.0, 3.0] and s.step == 3 and s.agent_id == 2
    for name in ("header", "velocity", "euler", "body_rates"):
        assert hasattr(s, name)
    c = ConsensusState()
    for name in (
        "e1",
        "e3",
        "q_ab1",
        "q_ae1",
        "r_ae1",
        "q_alpha2",
        "q_ab3",
        "q_ae3",
        "r_ae3",
        "q_alpha4",
        "step",
        "agent_id",
        "header",
    ):
        assert hasattr(c, name), name
    c.q_alpha2 = [0.1, 0.2, 0.3]
    c.q_alpha4 = [0.0] * 6
    assert len(c.q_alpha2) == 3 and len(c.q_alpha4) == 6
    u = AgentControl(thrust=14.4)
    u.torque = [0.0, 0.1, 0.0]
    assert u.thrust == 14.4 and len(u.torque) == 3


@pytest.mark.ros
def test_publisher_reaches_subscriber_in_another_process():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    smoke = [sys.executable, "-m", "blf_agent.smoke"]
    sub = spawn(smoke + ["sub", "--count", "25", "--timeout", "30"])
    pub = spawn(smoke + ["pub", "--count", "25", "--timeout", "30"])
    try:
        rc_sub, out_sub, err_sub = communicate(sub, 45)
        rc_pub, out_pub, err_pub = communicate(pub, 45)
    finally:
        stop(sub)
        stop(pub)
    assert rc_sub == 0, err_sub
    assert rc_pub == 0, err_pub
    assert "received steps 0..24 in order" in out_sub


def test_bootstrap_is_idempotent():
    stamp = ROOT / ".venv" / ".blf-installed"
    hashes = sorted((ROOT / "install").glob(".blf-hash-*"))
    before = [stamp.stat().st_mtime_ns] + [h.stat().st_mtime_ns for h in hashes]
    r = subprocess.run(["bash", str(ROOT / "scripts/bootstrap.sh")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "packages up to date" in r.stdout
    assert "workspace up to date" in r.stdout
    after = [stamp.stat().st_mtime_ns] + [h.stat().st_mtime_ns for h in hashes]
    assert before == after, "a second bootstrap run reinstalled or rebuilt something"


def test_repair_wheel_cmake_rewrites_once(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    import repair_wheel_cmake as rw

    d = tmp_path / "share" / "pkg" / "cmake"
    d.mkdir(parents=True)
    f = d / "export_pkg__rosidl_generator_pyExport.cmake"
    f.write_text(
        'INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;'
        '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"\n'
    )
    untouched = d / "other.cmake"
    untouched.write_text("set(X 1)\n")
    assert rw.repair(tmp_path) == [f]
    text = f.read_text()
    assert "/opt/python" not in text
    for part in text.split('"')[1].split(";"):
        assert pathlib.Path(part).is_dir(), part
    assert rw.repair(tmp_path) == []  # idempotent
    assert untouched.read_text() == "set(X 1)\n"
    # and the real venv holds no unrepaired file
    assert rw.repair(ROOT / ".venv") == []


def test_missing_prerequisite_names_the_debian_package(tmp_path):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "python3").symlink_to(os.path.realpath(sys._base_executable))
    for tool in ("g++", "make", "bash", "cat", "dirname", "sha256sum", "cut", "printf"):
        path = shutil.which(tool)
        if path:
            (bindir / tool).symlink_to(path)
    r = subprocess.run(
        ["bash", str(ROOT / "scripts/bootstrap.sh")],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PATH": str(bindir), "HOME": str(tmp_path)},
    )
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "cmake" in lines[0] and "apt-get install cmake" in lines[0]
    assert "Traceback" not in r.stderr
