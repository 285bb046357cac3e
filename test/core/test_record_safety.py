"""The run record survives its writer: rows on disk as the run goes, a killed writer's
record readable and completed by blf-report, a full disk one clear error with the rows
kept (record.Recorder, record.Record, record.rebuild_metrics).

The full-disk tests mount a small tmpfs (root only; skipped with the reason otherwise)
and always unmount it.
"""

import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import uuid

import numpy as np
import pytest

from proc import communicate, spawn, swarm_processes, wait_until

from helpers import ROOT

CFG = ROOT / "config"
BLF_RUN = [
    sys.executable,
    "-c",
    "import sys; from blf_core.tools.cli import run_main; sys.argv[0] = 'blf-run'; sys.exit(run_main())",
]


def _scenario(sets=("horizon=0.5",)):
    from blf_core.scenario.config import load_scenario

    return load_scenario(CFG / "s1_distributed.yaml", list(sets))


def _row(rec, k):
    n = rec.n
    truth = {"ab1": 1.0, "ae1": 2.0, "ab3": 3.0, "ae3": 4.0}
    rng = np.random.default_rng(k)
    from blf_core import kernels as kn

    rec.add(k, rng.normal(size=(n, 12)), rng.normal(size=(n, 4)), rng.normal(size=(n, kn.D_LEN)), truth)


def _disk_rows(path):
    from blf_core.record.store import Record

    return len(Record(path).data)


def test_rows_reach_the_disk_every_flush_interval_not_only_at_the_end(tmp_path):
    from blf_core.record.store import Record, Recorder

    now = [0.0]
    rec = Recorder(_scenario(), tmp_path, flush_interval=1.0, clock=lambda: now[0])
    m0 = json.loads((tmp_path / "metrics.json").read_text())
    assert m0["completed"] is False and m0["in_progress"] is True and m0["writer_pid"] == os.getpid()
    assert (tmp_path / "config.yaml").exists() and (tmp_path / "columns.json").exists()
    for k in range(10):
        _row(rec, k)
    assert _disk_rows(tmp_path) == 0  # less than a second: still in memory
    now[0] = 1.0
    _row(rec, 10)
    assert _disk_rows(tmp_path) == 11  # the interval passed: every row so far is on disk
    for k in range(11, 20):
        _row(rec, k)
    assert _disk_rows(tmp_path) == 11
    m = rec.write(tmp_path, True)
    r = Record(tmp_path)
    assert len(r.data) == 20 == m["rows"] and r.metrics["completed"] is True and "in_progress" not in r.metrics
    np.testing.assert_array_equal(r.data, rec.data())  # %.17g: the floats read back exactly


def test_a_partial_last_line_of_a_killed_writer_is_left_out(tmp_path):
    from blf_core.record.store import Record, Recorder

    rec = Recorder(_scenario(), tmp_path, flush_interval=0.0)
    for k in range(5):
        _row(rec, k)
    with open(tmp_path / "timeseries.csv", "ab") as f:
        f.write(b"0.05,5,1.0,2.")  # the start of a row whose write was cut
    r = Record(tmp_path)
    assert len(r.data) == 5 and list(r.col("step")) == [0, 1, 2, 3, 4]


@pytest.mark.slow
def test_a_killed_blf_run_keeps_its_rows_and_blf_report_completes_the_metrics(tmp_path):
    from blf_core.record.store import FLUSH_INTERVAL, Record

    out = tmp_path / "run"
    p = spawn(
        [
            *BLF_RUN,
            str(CFG / "s1_distributed.yaml"),
            "--set",
            "horizon=5000",
            "--out",
            str(out),
            "--no-report",
            "--progress",
        ]
    )
    try:
        # wait until some rows are on disk (the offline engine is fast: thousands of steps per s)
        assert wait_until(lambda: (out / "timeseries.csv").exists() and _disk_rows(out) > 2000, 120)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
    r = Record(out)
    assert r.metrics["in_progress"] is True and r.metrics["completed"] is False
    np.testing.assert_array_equal(r.col("step"), np.arange(len(r.data)))
    code, stdout, stderr = communicate(spawn([sys.executable, "-m", "blf_core.tools.report", str(out)]), 120)
    assert code == 0 and "metrics.json rebuilt from its rows (completed: false)" in stdout, stdout + stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and m["rows"] == len(r.data) and m["steps"] == len(r.data) - 1
    assert "stopped at step" in m["stop_reason"] and m["barrier_check_t0"]
    assert m["rmse_position_m"]["mean"] > 0 and (out / "report.md").exists()
    assert FLUSH_INTERVAL <= 1.0
    # a second report leaves the rebuilt metrics as they are
    code, stdout, _ = communicate(spawn([sys.executable, "-m", "blf_core.tools.report", str(out)]), 120)
    assert code == 0 and "rebuilt" not in stdout and json.loads((out / "metrics.json").read_text()) == m


# ------------------------------------------------------------------ full disk
@contextlib.contextmanager
def small_disk(size_kib):
    mnt = pathlib.Path(f"/tmp/blf-full-{uuid.uuid4().hex[:8]}")
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(mnt)], capture_output=True, text=True
    )
    if r.returncode != 0:
        mnt.rmdir()
        pytest.skip(f"cannot mount a small tmpfs for the full-disk test: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
        mnt.rmdir()


def _check_full_disk_record(out, text):
    from blf_core.record.store import Record

    assert "Traceback" not in text
    errors = [ln for ln in text.splitlines() if "No space left on device" in ln]
    assert any(str(out / "timeseries.csv") in ln for ln in errors), text
    r = Record(out)
    m = r.metrics
    assert m["completed"] is False and "No space left on device" in m["record_error"]
    assert m["rows"] == len(r.data) > 0
    np.testing.assert_array_equal(r.col("step"), np.arange(len(r.data)))
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]
    return m


@pytest.mark.timeout(180)
def test_blf_run_on_a_full_disk_says_so_in_one_line_and_keeps_the_rows():
    with small_disk(192) as mnt:
        out = mnt / "run"
        code, stdout, stderr = communicate(
            spawn(
                [*BLF_RUN, str(CFG / "s1_distributed.yaml"), "--set", "horizon=100", "--out", str(out), "--no-progress"]
            ),
            120,
        )
        assert code == 1, stdout + stderr
        _check_full_disk_record(out, stderr)
        assert len([ln for ln in stderr.splitlines() if ln.strip()]) == 1, stderr


def _full_disk_metrics(tmp_path, monkeypatch, reserve, m):
    """write_metrics(m) over a first metrics.json of *reserve* bytes, the disk full (every new
    file refused with ENOSPC); the metrics read back."""
    import errno

    from blf_core.record import store

    tmp_path.mkdir()
    (tmp_path / "metrics.json").write_text(" " * (reserve - 1) + "\n")

    def full(path, text):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(store, "atomic_write", full)
    store.write_metrics(tmp_path, m)
    raw = (tmp_path / "metrics.json").read_bytes()
    assert len(raw) == reserve  # in place: not a byte more than was reserved
    return json.loads(raw)


def test_a_full_disk_keeps_the_swarms_history_before_the_rest_of_the_metrics(tmp_path, monkeypatch):
    """write_metrics on a full disk: the whole metrics where they fit (compact), else the
    essentials with membership, launcher and timing in that order as far as they fit, and
    metrics_cut naming what was left out."""
    m = {
        "completed": False,
        "stop_reason": "cannot write the run record: ...",
        "agents": 6,
        "rmse_position_m": {"per_agent": {str(a): 0.1 * a for a in range(1, 7)}, "mean": 0.35},
        "membership": {"faults": [{"kind": "kill", "agent": 2, "t": 60.0, "detection_s": 0.53}]},
        "launcher": {"faults": [{"kind": "kill", "agent": 2}]},
        "timing": {"agents": {str(a): {"p99": "x" * 600} for a in range(1, 7)}},
    }
    whole = len(json.dumps(m, separators=(",", ":")))
    got = _full_disk_metrics(tmp_path / "a", monkeypatch, whole + 10, m)
    assert got == m
    got = _full_disk_metrics(tmp_path / "b", monkeypatch, 1500, m)
    assert got["membership"] == m["membership"] and got["launcher"] == m["launcher"]
    assert "timing" not in got and "rmse_position_m" not in got
    assert "left out rmse_position_m, timing" in got["metrics_cut"] and got["stop_reason"] == m["stop_reason"]
    got = _full_disk_metrics(tmp_path / "c", monkeypatch, 300, m)  # membership fits, launcher does not
    assert set(got) == {"completed", "stop_reason", "agents", "membership", "metrics_cut"}, got
    got = _full_disk_metrics(tmp_path / "d", monkeypatch, 250, m)
    assert set(got) == {"completed", "stop_reason", "agents", "metrics_cut"}, got


def test_the_reserve_grows_with_the_agents_and_the_fault_schedule():
    from blf_core.record.store import METRICS_RESERVE, metrics_reserve
    from blf_core.scenario.config import load_scenario

    plain = load_scenario(CFG / "helix4_distributed.yaml")
    faults = load_scenario(CFG / "helix4_distributed.yaml", ["timing.mode=async", "timing.faults=kill 3@5,start 3@6"])
    assert metrics_reserve(plain) == METRICS_RESERVE + 4 * 1024
    assert metrics_reserve(faults) == metrics_reserve(plain) + 2 * 2048


@pytest.mark.timeout(180)
def test_an_async_run_on_a_full_disk_keeps_its_membership_record():
    """Helix4 offline on its own clocks, agent 3 killed at 1 s and started at 1.5 s, on a disk that
    fills a few seconds in: the final metrics, written into the reserved space, still hold the
    kill and the start (what the rows cannot rebuild)."""
    with small_disk(3072) as mnt:
        out = mnt / "run"
        sets = ["timing.mode=async", "timing.faults=kill 3@1,start 3@1.5", "horizon=100"]
        cmd = [*BLF_RUN, str(CFG / "helix4_distributed.yaml"), "--out", str(out), "--no-progress"]
        code, stdout, stderr = communicate(spawn(cmd + [x for s in sets for x in ("--set", s)]), 120)
        assert code == 1, stdout + stderr
        m = _check_full_disk_record(out, stderr)
        assert m["t_final"] > 2.0, m["t_final"]
        kinds = [(f["kind"], f["agent"]) for f in m["membership"]["faults"]]
        assert kinds == [("kill", 3), ("start", 3)], m["membership"]


@pytest.mark.ros
@pytest.mark.timeout(300)
@pytest.mark.slow
def test_the_swarm_on_a_full_disk_stops_with_the_path_and_keeps_the_rows():
    with small_disk(512) as mnt:
        out = mnt / "run"
        cmd = [
            sys.executable,
            "-m",
            "blf_sim.launch",
            str(CFG / "s1_distributed.yaml"),
            "--set",
            "horizon=100",
            "--out",
            str(out),
            "--domain-id",
            os.environ["ROS_DOMAIN_ID"],
            "--grace",
            "2",
            "--step-timeout",
            "5",
        ]
        code, stdout, stderr = communicate(spawn(cmd, cwd=ROOT), 240)
        assert code == 1, stdout + stderr
        logs = "".join(p.read_text(errors="replace") for p in (out / "logs").iterdir())
        assert "Traceback" not in logs  # (what of them still fitted on the disk)
        m = _check_full_disk_record(out, stdout + stderr)
        assert "No space left on device" in m["stop_reason"]
        assert swarm_processes(out) == []
