"""Property-based fuzzing of every entry point (hypothesis): for every scenario key and every
option of every command-line tool, generated values (huge, tiny, zero, negative, NaN, inf,
wrong types, long and non-ASCII strings, empty) give either a valid input or a refusal: exit 2
with one error line, no traceback, nothing written. No value reaches a library's exception.

Every tool runs in this process on its own arguments. So that a *valid* value starts nothing,
``--out`` is a folder that holds a file (refused without ``--resume`` / ``--force``, after every
other check), blf-topology's FILE does not exist, and blf-topic's and blf-bench's options go only
through their parsers and checks. Not fuzzed: ``--scheduler`` and ``--storage`` (a valid value
connects to a host: their parsers are fuzzed on their own, offline), ``--out`` itself.

The budget: BLF_FUZZ_EXAMPLES examples per test (default 150, CI); a longer run:
``BLF_FUZZ_EXAMPLES=5000 scripts/test.sh test/system/test_fuzz.py`` (docs/PERFORMANCE.md).
"""

import contextlib
import io
import math
import os
import pathlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blf_core import limits
from blf_core.errors import MAX_MESSAGE, BlfError
from blf_core.scenario.config import DERIVED_KEYS, load_scenario

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed_robust.yaml"
EXAMPLES = int(os.environ.get("BLF_FUZZ_EXAMPLES", "150"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,  # no timed test: pytest-timeout catches a hang
    database=None,  # writes nothing (the property checks that)
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=os.environ.get("BLF_FUZZ_RANDOM") != "1",  # CI: the same examples every run
)
MAX_LINE = MAX_MESSAGE + 40
"""Longest error line accepted: "tool: error: " and a message (a refusal names the value, it
never echoes it whole)."""

SPECIAL = [
    "1e308",
    "-1e308",
    "1e-320",
    "5e-324",
    "0",
    "-0.0",
    "-1",
    "2",
    "1.5",
    str(2**63),
    str(-(2**63) - 1),
    "9" * 400,
    "nan",
    ".nan",
    "inf",
    "-inf",
    ".inf",
    "-.inf",
    "",
    " ",
    "~",
    "null",
    "true",
    "no",
    "[]",
    "{}",
    "[1, 2]",
    "[.nan, 1]",
    "{a: 1}",
    "'1'",
    "x" * 5000,
    "ü€😀",
    "\u202e\u0000",
    "a,b,c",
    "1:2",
    "@",
    "1@1",
    "kill 1@1e308",
    "[[0, 1], [1]]",
    "/",
    "..",
]
VALUES = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.text(max_size=120),
)


def _flat(d, prefix=""):
    out = []
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out += _flat(v, f"{prefix}{k}.")
        else:
            out.append(prefix + k)
    return out


SCENARIO_KEYS = sorted(k for k in _flat(load_scenario(S1).resolved()) if k not in DERIVED_KEYS)


def _tree(*roots):
    """Every path under *roots* with its size and mtime: what a refusal must leave as it was."""
    out = {}
    for r in roots:
        for p in sorted(pathlib.Path(r).rglob("*")):
            st_ = p.lstat()
            out[str(p)] = (st_.st_size, st_.st_mtime_ns)
    return out


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    """(busy --out folder, cwd); the cwd is a folder of its own, so a relative default is seen."""
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "mine.txt").write_text("mine")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    return busy, cwd


def _call(main, argv):
    """(exit code, stdout, stderr) of ``main(argv)`` in this process; an argparse exit is its code."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def _assert_refused_cleanly(code, err, before, after, what):
    assert code == 2, (what, code, err)
    assert "Traceback" not in err, (what, err)
    lines = err.strip().splitlines()
    assert lines, what
    last = lines[-1]
    assert "error:" in last and len(last) <= MAX_LINE, (what, last[:800])
    if not err.lstrip().startswith("usage:"):  # argparse prints its usage first; the tools one line
        assert len(lines) == 1, (what, err)
    assert before == after, (what, sorted(set(after) ^ set(before)))


# ------------------------------------------------------------------ scenario keys
@FUZZ
@given(key=st.sampled_from(SCENARIO_KEYS), value=VALUES, asynchronous=st.booleans())
def test_every_scenario_key_loads_or_is_refused_with_one_line(key, value, asynchronous):
    from blf_core.control import checker

    sets = (["timing.mode=async"] if asynchronous and key != "timing.mode" else []) + [f"{key}={value}"]
    try:
        scn = load_scenario(S1, sets)
        checker.check(scn)
    except BlfError as exc:
        text = str(exc)
        assert text and "\n" not in text and len(text) <= MAX_LINE, (key, value, text[:800])


# ------------------------------------------------------------------ tools with --out
def _tools():
    from blf_core.studies import robustness, sweep, tune
    from blf_core.tools import cli
    from blf_sim import launch

    scn = str(S1)
    return {
        "blf-run": (
            cli.run_main,
            [scn],
            ["--set", "--timing", "--kill", "--start", "--graph", "--mode"],
        ),
        "blf-tune": (
            tune.main,
            [scn],
            [
                "--set",
                "--trials",
                "--workers",
                "--objectives",
                "--safety",
                "--max-rotor-thrust",
                "--range",
                "--robust",
                "--robust-seeds",
                "--seed",
                "--horizon",
                "--sampler",
                "--study",
            ],
        ),
        "blf-sweep": (
            sweep.main,
            [scn],
            [
                "--set",
                "--samples",
                "--agents",
                "--fill",
                "--edge-prob",
                "--gains",
                "--max-rotor-thrust",
                "--seed",
                "--workers",
                "--horizon",
            ],
        ),
        "blf-robustness": (
            robustness.main,
            [scn],
            ["--set", "--delays", "--losses", "--seeds", "--workers", "--horizon"],
        ),
        "blf-launch": (
            launch.main,
            [scn, "--quiet"],
            [
                "--set",
                "TOPOLOGY",  # the positional argument after the scenario
                "--step-timeout",
                "--startup-timeout",
                "--grace",
                "--domain-id",
                "--agents-per-process",
                "--timing",
                "--kill",
                "--start",
                "--graph",
            ],
        ),
    }


TOOLS = _tools()
TOOL_OPTIONS = [(tool, opt) for tool, (_, _, opts) in TOOLS.items() for opt in opts]


@pytest.mark.timeout(900)
@pytest.mark.parametrize("tool", sorted(TOOLS))
def test_every_option_of_a_tool_is_refused_cleanly_and_writes_nothing(tool, sandbox):
    main, head, options = TOOLS[tool]
    busy, cwd = sandbox

    @FUZZ
    @given(option=st.sampled_from(options), value=VALUES)
    def check(option, value):
        if option == "--set" and "=" not in value:
            value = f"{value}={value}"  # a KEY=VALUE entry, both parts generated
        before = _tree(busy, cwd)
        given_ = [value] if option == "TOPOLOGY" else [option, value]
        code, _out, err = _call(main, [*head, "--out", str(busy), *given_])
        _assert_refused_cleanly(code, err, before, _tree(busy, cwd), (tool, option, value[:80]))

    check()


@FUZZ
@given(key=st.sampled_from(SCENARIO_KEYS), value=VALUES)
def test_blf_check_answers_every_scenario_value_with_a_verdict_or_one_line(key, value, sandbox):
    from blf_core.tools import cli

    busy, cwd = sandbox
    before = _tree(busy, cwd)
    code, out, err = _call(cli.check_main, [str(S1), "--set", f"{key}={value}"])
    assert "Traceback" not in err and before == _tree(busy, cwd), (key, value, err)
    if code == 2:
        assert err.count("\n") == 1 and len(err) <= MAX_LINE + 20, (key, value, err[:800])
    else:
        assert code in (0, 1) and out, (key, value, code, err)


@FUZZ
@given(args=st.lists(VALUES, min_size=1, max_size=3))
def test_blf_report_refuses_what_is_not_a_run_record(args, sandbox):
    from blf_core.tools import report

    busy, cwd = sandbox
    args = [a for a in args if a.strip() not in ("", ".", "./")] or ["no-such-run"]
    before = _tree(busy, cwd)
    code, _out, err = _call(report.main, args)
    _assert_refused_cleanly(code, err, before, _tree(busy, cwd), ("blf-report", args))


@FUZZ
@given(option=st.sampled_from(["--node", "--timeout"]), value=VALUES)
def test_blf_topology_refuses_a_bad_option_before_ros(option, value, sandbox):
    from blf_sim import topology_tool

    busy, cwd = sandbox
    before = _tree(busy, cwd)
    code, _out, err = _call(topology_tool.main, [str(cwd / "no-such-topology.yaml"), option, value])
    _assert_refused_cleanly(code, err, before, _tree(busy, cwd), ("blf-topology", option, value[:80]))


# ------------------------------------------------------------------ parsers only
@FUZZ
@given(
    command=st.sampled_from(
        [
            ("hz", "--window"),
            ("hz", "--count"),
            ("hz", "--duration"),
            ("hz", "--timeout"),
            ("echo", "--count"),
            ("echo", "--timeout"),
            ("list", "--timeout"),
        ]
    ),
    value=VALUES,
)
def test_blf_topic_takes_only_values_in_their_ranges(command, value):
    from blf_agent.topic_tool import MAX_COUNT, MAX_SECONDS, build_parser

    cmd, option = command
    argv = [cmd] + (["/clock"] if cmd != "list" else []) + [option, value]
    code, _out, err = _call(lambda a: (build_parser().parse_args(a), 0)[1], argv)
    assert "Traceback" not in err
    if code == 0:
        parsed = getattr(build_parser().parse_args(argv), option.lstrip("-"))
        top = MAX_SECONDS if option in ("--duration", "--timeout") else MAX_COUNT
        assert math.isfinite(parsed) and 0 <= parsed <= top, (argv, parsed)
    else:
        assert code == 2 and "error:" in err.strip().splitlines()[-1], (argv, err)


@FUZZ
@given(
    option=st.sampled_from(
        ["--ros-n", "--ros-steps", "--offline-n", "--offline-steps", "--pings", "--realtime-n", "--realtime-s"]
    ),
    value=VALUES,
)
def test_blf_bench_options_are_parsed_and_bounded_before_anything_runs(option, value):
    from blf_sim import bench

    code, _out, err = _call(lambda a: (bench._parser().parse_args(a), 0)[1], [option, value])
    assert "Traceback" not in err
    if code == 0:
        error = bench.check_args(bench._parser().parse_args([option, value]))
        args = bench._parser().parse_args([option, value])
        top = limits.BENCH_MAX_STEPS
        sane = (
            all(2 <= n <= limits.BENCH_MAX_ROS_AGENTS for n in args.ros_n + args.realtime_n)
            and all(2 <= n <= limits.MAX_AGENTS for n in args.offline_n)
            and all(1 <= v <= top for v in (args.ros_steps, args.offline_steps, args.pings))
            and 0 < args.realtime_s <= 3600
        )
        assert (error is None) == sane, (option, value, error)
        assert error is None or len(error) <= MAX_LINE, error[:800]
    else:
        assert code == 2, (option, value, err)


@FUZZ
@given(value=VALUES)
def test_a_scheduler_address_is_parsed_or_refused(value):
    from blf_core.studies import harness as hs

    try:
        host, port = hs.parse_scheduler(value)
    except BlfError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("--scheduler")
    else:
        assert host and 0 < port < 65536


@FUZZ
@given(value=VALUES)
def test_a_storage_url_that_is_not_sqlite_is_refused_without_connecting(value, monkeypatch, sandbox):
    """check_storage on generated text: a URL SQLAlchemy cannot parse or load is refused in one
    line; no connection is made (create_engine is replaced: nothing may reach a host)."""
    import sqlalchemy

    from blf_core.studies import tune

    def no_engine(*a, **k):
        raise OSError("no connection in the fuzz test")

    monkeypatch.setattr(sqlalchemy, "create_engine", no_engine)
    busy, cwd = sandbox
    before = _tree(busy, cwd)
    try:
        tune.check_storage(value)
    except BlfError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("--storage"), str(exc)[:300]
    assert before == _tree(busy, cwd)
