"""Input files that would take the machine instead of giving an error: special files,
oversized files, alias bombs, deep nesting, duplicate and non-name keys; and numbers
written as users write them (1e-5). Each is one error line, exit 2, nothing written."""

import os
import subprocess
import sys

import pytest

from blf_core.scenario.config import MAX_YAML_BYTES, apply_overrides, read_yaml
from blf_core.errors import ConfigError

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")
)


def blf_run(root, scenario, out, *extra, timeout=60):
    return subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from blf_core.tools.cli import run_main; sys.argv[0] = 'blf-run'; sys.exit(run_main())",
            str(scenario),
            "--out",
            str(out),
            *extra,
        ],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    "kind, text, expect",
    [
        ("alias_bomb", BOMB, "YAML aliases (*name) are not accepted"),
        ("deep", "a: " + "[" * 200 + "]" * 200 + "\n", "nesting deeper than 32 levels"),
        ("duplicate", "dt: 0.01\nhorizon: 1.0\ndt: 0.02\n", "duplicate key 'dt'"),
        ("list_key", "? [1, 2]\n: 3\n", "a mapping key that is itself a mapping or list"),
        ("number_key", "1: 2\ndt: 0.01\n", "keys must be names, got 1"),
    ],
)
def test_hostile_yaml_is_one_error_line(tmp_path, root, kind, text, expect):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    r = blf_run(root, f, tmp_path / "out")
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and expect in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.timeout(60)
def test_special_and_oversized_files_are_refused_unread(tmp_path, root):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # reading it would block forever
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * MAX_YAML_BYTES + "\ndt: 0.01\n")
    for path, expect in (
        (fifo, "is not a regular file"),
        ("/dev/zero", "is not a regular file"),
        (big, f"more than the {MAX_YAML_BYTES}"),
    ):
        r = blf_run(root, path, tmp_path / "out", timeout=30)
        assert r.returncode == 2 and expect in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "out").exists()


def test_exponent_numbers_are_numbers(tmp_path):
    raw = apply_overrides({"gains": {}}, ["gains.k1=1e-5", "horizon=1e3", "gains.k3=2.2E-5", "name=1e"])
    assert raw["gains"]["k1"] == 1e-5 and isinstance(raw["gains"]["k1"], float)
    assert raw["horizon"] == 1000.0 and raw["gains"]["k3"] == 2.2e-5
    assert raw["name"] == "1e"  # not a number: stays text
    f = tmp_path / "s.yaml"
    f.write_text("k1: 1e-5\nk2: -3E+2\nplain: 10\nversion: 1.2.3\n")
    d = read_yaml(f)
    assert d == {"k1": 1e-5, "k2": -300.0, "plain": 10, "version": "1.2.3"}
    assert isinstance(d["plain"], int)


def test_error_lines_do_not_echo_a_huge_value(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("initial: [" + ", ".join(["1"] * 20000) + "]\n")
    with pytest.raises(ConfigError) as e:
        from blf_core.scenario.config import check_mapping

        check_mapping(read_yaml(f)["initial"], "initial", ["X1"])
    assert len(str(e.value)) < 200


@pytest.mark.parametrize(
    "sets, expect",
    [
        (["topology={agent_ids: [1, 5000000000], edges: [1, 5000000000]}"], "agent id 5000000000 outside"),
        (["horizon=1.0e+9"], "GiB allowed: shorten the horizon or raise dt"),
        (["name=" + "n" * 4000], "name: must be 1..100 characters"),
    ],
)
def test_sizes_are_refused_before_anything_is_allocated(tmp_path, root, sets, expect):
    r = blf_run(root, root / "config/s1_distributed.yaml", tmp_path / "out", *[a for s in sets for a in ("--set", s)])
    assert r.returncode == 2 and expect in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert len(r.stderr) < 400 and not (tmp_path / "out").exists()


@pytest.mark.timeout(60)
def test_a_huge_topology_is_refused_before_its_matrices_exist(tmp_path, root):
    from blf_core.model.graph import MAX_AGENTS

    n = 10**6
    topo = tmp_path / "topo.yaml"
    topo.write_text("topology:\n  agent_ids: [" + ", ".join(map(str, range(1, n + 1))) + "]\n  edges: [1, 2]\n")
    if topo.stat().st_size > MAX_YAML_BYTES:  # refused even earlier, by its size
        expect = "bytes"
    else:
        expect = f"more than the {MAX_AGENTS} supported"
    from blf_core.scenario.config import load_scenario

    with pytest.raises(ConfigError, match=expect):
        load_scenario(root / "config/s1_distributed.yaml", topology=topo)
    small = tmp_path / "topo2.yaml"
    small.write_text("topology:\n  agent_ids: [" + ", ".join(map(str, range(1, 10**4 + 1))) + "]\n  edges: [1, 2]\n")
    with pytest.raises(ConfigError, match=f"10000 agents, more than the {MAX_AGENTS} supported"):
        load_scenario(root / "config/s1_distributed.yaml", topology=small)


def test_record_size_bound_counts_the_record_columns():
    from blf_core.scenario.config import RECORD_AGENT_COLS, RECORD_GLOBAL_COLS
    from blf_core.record.store import AGENT_COLS, GLOBAL_COLS

    assert (RECORD_GLOBAL_COLS, RECORD_AGENT_COLS) == (len(GLOBAL_COLS), len(AGENT_COLS))


def test_an_output_path_that_cannot_be_written_is_refused_before_the_run(tmp_path, root):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for out, expect in (
        ("/proc/blf-x", "cannot write the run record there"),
        (str(afile), "exists and is not a directory"),
        (str(afile / "sub"), "cannot write the run record there"),
    ):
        r = blf_run(root, root / "config/s1_distributed.yaml", out, "--set", "horizon=1000")
        assert r.returncode == 2 and expect in r.stderr and r.stderr.count("\n") == 1, (out, r.stderr)
    assert afile.read_text() == "x"


def test_launcher_refuses_an_output_path_that_is_a_file(tmp_path, root):
    afile = tmp_path / "afile"
    afile.write_text("x")
    r = subprocess.run(
        [sys.executable, "-m", "blf_sim.launch", str(root / "config/s1_distributed.yaml"), "--out", str(afile)],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "exists and is not a directory" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr and afile.read_text() == "x"


@pytest.mark.parametrize(
    "name, value, expect",
    [
        (
            "ROS_AUTOMATIC_DISCOVERY_RANGE",
            "localhost",
            "environment ROS_AUTOMATIC_DISCOVERY_RANGE: must be one of SUBNET, "
            "LOCALHOST, OFF, SYSTEM_DEFAULT, got 'localhost'",
        ),
        (
            "RMW_IMPLEMENTATION",
            "rmw_cyclonedds_cpp",
            "environment RMW_IMPLEMENTATION: 'rmw_cyclonedds_cpp' is not installed here (installed: rmw_fastrtps_cpp)",
        ),
        ("BLF_EXECUTOR", "fast" * 100, "environment BLF_EXECUTOR: must be one of lean, single, events, got 'fastfast"),
        ("BLF_JIT", "yes", "environment BLF_JIT: must be one of 0, 1, got 'yes'"),
        ("BLF_PARAM_SERVICES", "true", "environment BLF_PARAM_SERVICES: must be one of 0, 1, got 'true'"),
        ("BLF_PROFILE_CLOCK", "CPU", "environment BLF_PROFILE_CLOCK: must be one of wall, cpu, thread, got 'CPU'"),
        ("BLF_PROFILE_DIR", "/proc/blf-prof", "environment BLF_PROFILE_DIR: '/proc/blf-prof': cannot write there"),
    ],
)
def test_launcher_refuses_a_bad_environment_value_before_starting_anything(tmp_path, root, name, value, expect):
    env = dict(os.environ, **{name: value})
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "blf_sim.launch", str(root / "config/s1_distributed.yaml"), "--out", str(out)],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert r.returncode == 2 and expect in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and len(r.stderr) < 300 and "Traceback" not in r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "setting, expect",
    [
        ("horizon=1e308", "horizon: |1e+308| is more than 1e+100"),
        ("dt=1e-320", "dt: |1e-320| is less than 1e-100"),
        ("dt=1e-99", "is 1e+101 steps, far more than a run record can hold"),
        ("gains.k2=" + "9" * 400, "gains.k2: must be a finite float64, got 99999"),
        ("name=../../escape", "name: must not contain '/' or be made of dots only"),
        ("name=a/b", "name: must not contain '/'"),
        ("name=..", "made of dots only"),
        ("timing.loss=bernoulli:0.5", "--set timing.loss: timing.mode is lockstep"),
    ],
)
def test_values_that_overflow_or_escape_are_refused_in_one_line(tmp_path, root, setting, expect):
    r = blf_run(root, root / "config/s1_distributed.yaml", tmp_path / "out", "--set", setting)
    assert r.returncode == 2 and expect in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and len(r.stderr) < 400 and not (tmp_path / "out").exists()


def test_an_empty_output_path_is_refused(tmp_path, root):
    before = sorted(p.name for p in root.iterdir())
    r = blf_run(root, root / "config/s1_distributed.yaml", "")
    assert r.returncode == 2 and "--out: an empty path" in r.stderr, r.stderr
    assert sorted(p.name for p in root.iterdir()) == before  # nothing written where it runs


@pytest.mark.parametrize(
    "opt, value, expect",
    [
        ("--step-timeout", "1e308", "--step-timeout: must be 0.01..3600 s, got 1e+308"),
        ("--step-timeout", "0.001", "--step-timeout: must be 0.01..3600 s"),
        ("--startup-timeout", "1e6", "--startup-timeout: must be 0.1..3600 s"),
        ("--grace", "nan", "--grace: must be 0.01..600 s, got nan"),
    ],
)
def test_launcher_timeouts_outside_the_nodes_ranges_are_refused_before_start(tmp_path, root, opt, value, expect):
    out = tmp_path / "run"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "blf_sim.launch",
            str(root / "config/s1_distributed.yaml"),
            "--out",
            str(out),
            opt,
            value,
        ],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and expect in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "corrupt, expect",
    [
        ({"metrics.json": b"{not json"}, "metrics.json: not valid JSON"),
        ({"metrics.json": b"[1, 2, 3]"}, "metrics.json: expected a JSON object, got list"),
        ({"metrics.json": b"\xff\xfe\x00binary"}, "metrics.json: not valid JSON"),
        ({"metrics.json": b"[" * 100000 + b"]" * 100000}, "metrics.json: not valid JSON"),
        ({"timeseries.csv": b""}, "timeseries.csv: not a run record's time series"),
        ({"timeseries.csv": None}, "timeseries.csv: not a run record's time series"),
        ({"config.yaml": b"- 1\n- 2\n"}, "config.yaml"),
    ],
)
def test_blf_report_refuses_a_corrupt_record_in_one_line(tmp_path, root, corrupt, expect):
    import shutil
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    d = tmp_path / "rec"
    run(load_scenario(root / "config/s1_distributed.yaml", ["horizon=0.1"]), d, progress=False)
    for name, data in corrupt.items():
        if data is None:  # a malformed middle row
            lines = (d / name).read_text().splitlines(keepends=True)
            data = "".join(lines[:3] + ["1,2,3,4\n"] + lines[3:]).encode()
        (d / name).write_bytes(data)
    r = subprocess.run(
        [sys.executable, "-m", "blf_core.tools.report", str(d)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2 and expect in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1
    shutil.rmtree(d)


@pytest.mark.slow
def test_blf_report_warns_when_metrics_and_rows_do_not_belong_together(tmp_path, root):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    d = tmp_path / "rec"
    run(load_scenario(root / "config/s1_distributed.yaml", ["horizon=1"]), d, progress=False)
    data = (d / "timeseries.csv").read_bytes()
    (d / "timeseries.csv").write_bytes(data[: len(data) // 3])  # cut mid-line after the run
    r = subprocess.run(
        [sys.executable, "-m", "blf_core.tools.report", str(d)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert "metrics.json says 101 rows, timeseries.csv holds" in r.stderr and "do not belong together" in r.stderr


@pytest.mark.parametrize(
    "extra, expect",
    [
        (
            ["--timing", "realtime", "--agents-per-process", "2", "--kill", "1@1"],
            "--kill / --start (timing.faults) need one agent per process (--agents-per-process 2)",
        ),
        (["--set", "timing.rtf=0.5", "--set", "horizon=-1"], "horizon"),
        (["--set", "timing.qos=best_effort"], "--set timing.qos: timing.mode is lockstep"),
        (["--timing", "realtime", "--set", "timing.rtf=101"], "timing.rtf: must be in [0.01, 100], got 101"),
        # the real-time links are the real ones: the offline link models would change nothing
        (
            ["--timing", "realtime", "--set", "timing.loss=bernoulli:0.1", "--set", "timing.jitter=0.002"],
            "--set timing.loss: timing.mode is realtime",
        ),
        (["--timing", "realtime", "--set", "timing.state_delay=fixed:0.01"], "--set timing.state_delay: timing.mode"),
    ],
)
def test_launcher_refusals_of_the_scenario_leave_no_folder(tmp_path, root, extra, expect):
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "blf_sim.launch", str(root / "config/s1_distributed.yaml"), "--out", str(out), *extra],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and expect in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


@pytest.mark.parametrize(
    "extra, expect",
    [
        (["--node", "/blf sim"], "--node: '/blf sim' is not a ROS node name"),
        (["--node", "/swarm//blf_sim"], "is not a ROS node name"),
        (["--timeout", "inf"], "--timeout: must be in (0, 3600] s, got inf"),
        (["--timeout", "nan"], "--timeout: must be in (0, 3600] s, got nan"),
        (["--timeout", "0"], "--timeout: must be in (0, 3600] s, got 0.0"),
        (["--timeout", "3600.001"], "--timeout: must be in (0, 3600] s, got 3600.001"),
    ],
)
def test_blf_topology_refuses_a_bad_name_or_timeout_before_ros_starts(root, extra, expect):
    r = subprocess.run(
        [sys.executable, "-m", "blf_sim.topology_tool", str(root / "config/topology_ring4.yaml"), *extra],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and expect in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr


def test_blf_topology_checks_the_file_and_takes_the_boundary_values(tmp_path, root):
    import argparse

    from blf_sim.topology_tool import check_args

    good = str(root / "config/topology_ring4.yaml")
    bad = tmp_path / "t.yaml"
    bad.write_text("blf_sim:\n  ros__parameters:\n    topology: {agents: [1, 2], adjacency: [[0, 1]]}\n")
    for node, timeout, f, expect in (
        ("/blf_sim", 3600.0, good, None),
        ("swarm/blf_sim", 1e-9, good, None),
        ("/blf_sim", 10.0, str(tmp_path / "none.yaml"), "no such file"),
        ("/blf_sim", 10.0, str(bad), "adjacency"),
    ):
        error = check_args(argparse.Namespace(node=node, timeout=timeout, file=f))
        assert (error is None) if expect is None else (expect in error), error
