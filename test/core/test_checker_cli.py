"""Barrier checker verdicts (hand-computed), CLI behaviour on good and bad input, run record."""

import json
import os
import subprocess
import sys

import pytest

from blf_core.control import checker
from blf_core.scenario.config import load_scenario

from helpers import ROOT

CFG = ROOT / "config"


def conds_by(scn, mode=None):
    return {(c.who, c.name): c for c in checker.check(scn, mode)}


def test_printed_centralized_values_violate_the_altitude_formation_barrier():
    c = conds_by(load_scenario(CFG / "s1_printed_centralized.yaml"))
    # e1(0) = z(0) - zd(0) = [0.25 - 0.5, 0.5 - 1, 0.05 - 0] = [-0.25, -0.5, 0.05]
    tb = c[("swarm", "||E1||^2 < kb1^2")]
    assert tb.value == pytest.approx(0.0625 + 0.25 + 0.0025) and tb.bound == 1.0 and tb.ok
    fb = c[("swarm", "E1^T L E1 < ke1^2")]
    # path graph: (e1 - e2)^2 + (e2 - e3)^2 = 0.25^2 + 0.55^2
    assert fb.value == pytest.approx(0.0625 + 0.3025) and fb.bound == pytest.approx(0.43**2)
    assert not fb.ok
    # e3(0) = [0, 3.5] - [0, 4] for every agent: inside the translational barriers
    assert c[("swarm", "||E3||^2 < kb3^2")].value == pytest.approx(0.75)
    assert c[("swarm", "E3^T (L x I2) E3 < ke3^2")].value == pytest.approx(0.0)
    assert checker.first_failure(list(c.values())).startswith("swarm: start outside the barrier E1^T L E1")


def test_printed_distributed_values_violate_agent2s_estimate():
    c = conds_by(load_scenario(CFG / "s1_printed_distributed.yaml"))
    # agent 2: r_ae1 = (e2 - e1)^2 + (e2 - e3)^2 = 0.365; (N/2) r = 0.5475 > 0.42^2 = 0.1764
    a2 = c[("agent 2", "(N/2) r_ae1i < ke1^2 (a_e1i > 0)")]
    assert a2.value == pytest.approx(1.5 * 0.365) and a2.bound == pytest.approx(0.1764) and not a2.ok
    # agent 1: r = 0.0625 -> 0.09375 < 0.1764
    assert c[("agent 1", "(N/2) r_ae1i < ke1^2 (a_e1i > 0)")].ok
    assert c[("agent 1", "N e1i^2 < kb1^2 (a_b1i > 0)")].value == pytest.approx(3 * 0.0625)


@pytest.mark.parametrize("name", ["s1_centralized", "s1_distributed", "s2_centralized", "s2_distributed"])
def test_shipped_variants_are_feasible(name):
    conds = checker.check(load_scenario(CFG / f"{name}.yaml"))
    assert all(c.ok for c in conds), checker.first_failure(conds)
    assert any(c.name.startswith("||e5i") for c in conds)  # the attitude barrier was evaluated


def cli(*args, timeout=120):
    return subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from blf_core.tools.cli import " + args[0] + " as m; sys.exit(m())",
            *args[1:],
        ],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def test_blf_check_reports_and_exit_codes():
    r = cli("check_main", str(CFG / "s1_printed_centralized.yaml"))
    assert r.returncode == 1 and "INFEASIBLE" in r.stdout and "VIOLATED" in r.stdout
    r = cli("check_main", str(CFG / "s1_centralized.yaml"))
    assert r.returncode == 0 and "feasible" in r.stdout
    r = cli("check_main", str(CFG / "s1_centralized.yaml"), "--json")
    conds = json.loads(r.stdout)
    assert len(conds) == 4 + 3  # Theorems 1-2 (4) and the attitude barrier of 3 agents
    assert r.returncode == 0 and all(c["ok"] for c in conds)


@pytest.mark.slow
def test_blf_run_writes_a_complete_record(tmp_path):
    out = tmp_path / "run"
    r = cli("run_main", str(CFG / "s1_centralized.yaml"), "--out", str(out), "--set", "horizon=2", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "columns.json",
        "config.yaml",
        "figures",
        "metrics.json",
        "report.md",
        "timeseries.csv",
    ]
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is True and m["steps"] == 400 and m["rows"] == 401  # dt = 5 ms
    for key in ("rmse_position_m", "steady_state_error_m", "settling_time_s", "min_barrier_margin"):
        assert key in m
    assert set(m["min_barrier_margin"]) == {"ab1", "ae1", "ab3", "ae3", "ab5"}
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    cols = json.loads((out / "columns.json").read_text())
    assert header == list(cols) and all(cols[c]["unit"] for c in header)
    assert {"x_1", "zd_3", "u1_2", "tau_psi_1", "ab5_2", "ab1", "alpha2_true_3"} <= set(header)


def test_refused_start_writes_nothing_and_force_keeps_the_partial_record(tmp_path):
    out = tmp_path / "refused"
    r = cli("run_main", str(CFG / "s1_printed_centralized.yaml"), "--out", str(out))
    assert r.returncode == 2 and not out.exists()
    assert r.stderr.count("\n") == 1 and "E1^T L E1 < ke1^2" in r.stderr and "0.365" in r.stderr
    assert "Traceback" not in r.stderr
    r = cli("run_main", str(CFG / "s1_printed_centralized.yaml"), "--out", str(out), "--force", "--no-progress")
    assert r.returncode == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and "a_e1" in m["stop_reason"] and m["rows"] == 0


def test_a_non_empty_out_is_refused_untouched_and_force_replaces_the_record(tmp_path):
    """blf-run into a DIR that holds something: exit 2, one line, nothing touched; with --force the
    record there is replaced whole (an earlier async run's ticks.csv does not stay beside it) and
    the other files stay."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "ticks.csv").write_text("stale")
    (out / "notes.txt").write_text("mine")
    args = [str(CFG / "s1_centralized.yaml"), "--out", str(out), "--set", "horizon=0.5", "--no-progress"]
    r = cli("run_main", *args)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert f"--out {out}: exists and is not empty" in r.stderr and "--force" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "ticks.csv"]
    r = cli("run_main", *args, "--force", "--no-report")
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["columns.json", "config.yaml", "metrics.json", "notes.txt", "timeseries.csv"]
    assert (out / "notes.txt").read_text() == "mine"


BAD = [
    ("yaml_syntax", "dt: [0.01\n", "YAML syntax error"),
    ("missing_key", "DROP:gains", "missing key 'gains'"),
    ("unknown_top", "nmae: x\n", "unknown key(s) ['nmae']"),
    ("unknown_gain", "SET:gains.kb11=1.0", "unknown key(s) ['kb11']"),
    ("wrong_type", "SET:gains.kb1=abc", "gains.kb1: expected a number, got 'abc'"),
    ("nan", "SET:gains.k1=.nan", "gains.k1: must be finite"),
    ("inf", "SET:dt=.inf", "dt: must be finite"),
    ("negative_gain", "SET:gains.k2=-1.0", "gains.k2: must be > 0, got -1.0"),
    ("zero_bound", "SET:gains.kb1=0", "gains.kb1: must be > 0, got 0.0"),
    ("bad_mode", "SET:mode=decentral", "mode: must be one of"),
    ("short_X1", "SET:initial.X1=[0.1, 0.2]", "initial.X1: expected 3 numbers, got 2"),
    ("disconnected", "SET:topology={agent_ids: [1, 2, 3], edges: [1, 2]}", "not connected"),
    ("asymmetric", "SET:topology={agent_ids: [1, 2, 3], adjacency: [0, 1, 0, 2, 0, 1, 0, 1, 0]}", "not symmetric"),
    ("self_loop", "SET:topology={agent_ids: [1, 2, 3], edges: [1, 2, 2, 3, 3, 3]}", "self-loop 3-3"),
    ("duplicate_edge", "SET:topology={agent_ids: [1, 2, 3], edges: [1, 2, 2, 3, 2, 1]}", "duplicate edge 1-2"),
    (
        "ids_mismatch",
        "SET:topology={agent_ids: [1, 2, 3, 4], edges: [1, 2, 2, 3, 3, 4]}",
        "trajectory.offsets: expected 4 [dx, dy, dz] rows",
    ),
    ("missing_topology_file", "SET:topology=nowhere.yaml", "topology file not found"),
    ("horizon_not_multiple", "SET:horizon=0.015", "not a whole number of steps"),
    ("bad_preset", "SET:trajectory=spiral", "unknown preset 'spiral'"),
    ("bad_param", "SET:params={mass: -1.0}", "params.mass: must be > 0"),
    ("bad_set_syntax", "RAW:--set=gains.kb1", "expected KEY=VALUE"),
    ("consensus_dt", "SET:dt=0.8", "discrete consensus filters"),
]


@pytest.mark.parametrize("case,edit,expect", BAD, ids=[b[0] for b in BAD])
def test_bad_input_gives_one_clear_line(tmp_path, case, edit, expect):
    import yaml

    src = (CFG / "s1_distributed.yaml").read_text()
    cfg = tmp_path / "scenario.yaml"
    (tmp_path / "topology_path3.yaml").write_text((CFG / "topology_path3.yaml").read_text())
    extra = []
    if edit.startswith("SET:"):
        extra = ["--set", edit[4:]]
        cfg.write_text(src)
    elif edit.startswith("DROP:"):
        d = yaml.safe_load(src)
        d.pop(edit[5:])
        cfg.write_text(yaml.safe_dump(d))
    elif edit.startswith("RAW:"):
        extra = [edit[4:]]
        cfg.write_text(src)
    else:
        cfg.write_text(src + edit)
    out = tmp_path / "out"
    for fn, args in (("run_main", ["--out", str(out)]), ("check_main", [])):
        r = cli(fn, str(cfg), *args, *extra)
        assert r.returncode == 2, (fn, r.stdout, r.stderr)
        assert "Traceback" not in r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and expect in lines[0], (fn, r.stderr)
        assert not out.exists()


def test_unreadable_file(tmp_path):
    if os.geteuid() == 0:
        r = cli("check_main", str(tmp_path))  # a directory (root can read any file)
        assert r.returncode == 2 and "is a directory" in r.stderr
    else:
        f = tmp_path / "x.yaml"
        f.write_text("dt: 1\n")
        f.chmod(0)
        r = cli("check_main", str(f))
        assert r.returncode == 2 and "cannot read" in r.stderr


def _sweep_sample(tmp_path, k):
    """Sample k of ``blf-sweep config/s1_distributed_tuned.yaml --seed 0 --agents 3:30 --fill
    0.001:0.01`` as a scenario file (sample 2: N = 30, dt lambda_max(L) = 0.149)."""
    import yaml

    from blf_core.scenario.config import load_scenario
    from blf_core.studies.sweep import draw_sample

    f = CFG / "s1_distributed_tuned.yaml"
    raw = yaml.safe_load(f.read_text())
    raw["horizon"] = 10.0
    raw, desc = draw_sample(raw, load_scenario(f, ["horizon=10"]), k, 0, (3, 30), (0.001, 0.01), 0.2, [])
    out = tmp_path / f"sample{k}.yaml"
    out.write_text(yaml.safe_dump(raw))
    return out, desc


def test_blf_check_says_whether_the_sampled_loop_is_stable_and_the_run_agrees(tmp_path):
    """The sampled-data note on a 30-agent sweep sample whose errors start at 0.1 % of the
    tightest barrier: its fastest formation mode (omega_f = 27.6 rad/s, omega_f dt = 0.276) is
    called unstable, and the run indeed crosses a barrier within 10 s; with the robust form's
    formation damping it is called stable and the run holds. The shipped scenario 1 is
    stable; centralized runs get no note."""
    from blf_core.engine import run
    from blf_core.scenario.config import load_scenario

    f, desc = _sweep_sample(tmp_path, 2)
    assert desc["agents"] == 30 and abs(desc["dt_lambda_max"] - 0.149) < 1e-3
    damped = ["control.form=robust", "control.attitude_filter=false", "control.formation_damping=0.1"]
    for sets, word, holds in (([], "UNSTABLE", False), (damped, "stable", True)):
        r = cli("check_main", str(f), *[a for s in sets for a in ("--set", s)])
        note = [ln for ln in r.stdout.splitlines() if ln.startswith("note: sampled-data")]
        assert len(note) == 1 and "omega dt = 0.276" in note[0], r.stdout
        assert note[0].split(": ")[-1].startswith(word), note[0]
        m = run(load_scenario(f, sets), tmp_path / word, progress=False, log=lambda s: None)
        assert m["completed"] == holds, m["stop_reason"]
    r = cli("check_main", str(CFG / "s1_distributed.yaml"))
    assert "growth on the implemented loop" in r.stdout and r.stdout.rstrip().endswith("stable"), r.stdout
    r = cli("check_main", str(CFG / "s1_distributed.yaml"), "--mode", "centralized")
    assert "sampled-data" not in r.stdout, r.stdout
