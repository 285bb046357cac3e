"""blf_core.limits and the table "Bounds" of docs/TROUBLESHOOTING.md hold together: every bound
of the module has its row with its value, every row names a bound of the module, and the bound
is read where the row says it is checked."""

import re

from blf_core import limits

from helpers import ROOT

DOC = ROOT / "docs" / "TROUBLESHOOTING.md"


def _bounds():
    return {k: v for k, v in vars(limits).items() if k.isupper() and not k.startswith("_")}


def _rows():
    text = DOC.read_text().split("## Bounds", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`"):
            for name in re.findall(r"`([A-Z_]+)`", cells[0]):
                rows[name] = cells
    return rows


def _numbers(v):
    if isinstance(v, dict):
        return [x for lo_hi in v.values() for x in lo_hi]
    return list(v) if isinstance(v, tuple) else [v]


def test_every_bound_has_its_row_and_every_row_its_bound():
    bounds, rows = _bounds(), _rows()
    assert sorted(bounds) == sorted(rows), sorted(set(bounds) ^ set(rows))


def test_every_row_states_its_bounds_value():
    rows = _rows()
    for name, v in _bounds().items():
        value = rows[name][1]
        for x in _numbers(v):
            shown = {f"{x:g}", str(x), f"{int(x)}" if float(x).is_integer() else f"{x:g}"}
            assert any(re.search(rf"(?<![0-9.e+]){re.escape(s)}(?![0-9])", value) for s in shown), (name, x, value)


def test_every_bound_is_read_where_its_row_says():
    src = ROOT / "src"
    for name, cells in _rows().items():
        for where in re.findall(r"`([a-z_/]+\.py)`", cells[3]):
            (path,) = [p for p in src.rglob(where.split("/")[-1]) if str(p).endswith(where) and "build" not in p.parts]
            # the bound itself, or the function of limits.py that the row names as its check
            readers = [name] + [f for f in re.findall(r"`([a-z_]+)`", cells[3]) if hasattr(limits, f)]
            assert any(r in path.read_text() for r in readers), (name, where)


# ------------------------------------------------------------------ each bound at its boundary
def _refused(fn, *args):
    from blf_core.errors import BlfError

    try:
        fn(*args)
    except BlfError as exc:
        return str(exc)
    return None


def test_scenario_bounds_take_their_value_and_refuse_one_past_it(tmp_path):
    import argparse

    from blf_core.model import graph
    from blf_core.scenario.config import load_scenario, read_yaml
    from blf_sim.launch import check_options

    s1 = ROOT / "config" / "s1_distributed.yaml"
    assert _refused(load_scenario, s1, ["name=" + "n" * limits.MAX_NAME]) is None
    assert "name: must be 1..100 characters" in _refused(load_scenario, s1, ["name=" + "n" * (limits.MAX_NAME + 1)])
    async_ = ["timing.mode=async"]
    assert _refused(load_scenario, s1, async_ + [f"timing.skew_ppm={limits.MAX_SKEW_PPM}"]) is None
    assert "at most 99999" in _refused(load_scenario, s1, async_ + [f"timing.skew_ppm={limits.MAX_SKEW_PPM + 1}"])
    ids = {"agent_ids": [0, limits.MAX_AGENT_ID], "edges": [0, limits.MAX_AGENT_ID], "weights": [1.0]}
    assert _refused(graph.from_dict, ids) is None
    ids = dict(ids, agent_ids=[0, limits.MAX_AGENT_ID + 1], edges=[0, limits.MAX_AGENT_ID + 1])
    assert "outside 0..2147483647" in _refused(graph.from_dict, ids)
    n = limits.MAX_AGENTS
    chain = [x for k in range(1, n + 1) for x in (k, k + 1)]  # the path 1-2-...-(n + 1), as id pairs
    path = {"agent_ids": list(range(1, n + 1)), "edges": chain[: 2 * (n - 1)], "weights": [1.0] * (n - 1)}
    assert _refused(graph.from_dict, path) is None
    path = {"agent_ids": list(range(1, n + 2)), "edges": chain, "weights": [1.0] * n}
    assert "1001 agents, more than the 1000 supported" in _refused(graph.from_dict, path)
    # a file of exactly MAX_YAML_BYTES is read, one byte more is not
    f = tmp_path / "big.yaml"
    f.write_text("a: 1\n" + "#" * (limits.MAX_YAML_BYTES - 6) + "\n")
    assert f.stat().st_size == limits.MAX_YAML_BYTES and read_yaml(f, "scenario") == {"a": 1}
    f.write_text("a: 1\n" + "#" * (limits.MAX_YAML_BYTES - 5) + "\n")
    assert "more than the 1048576" in _refused(read_yaml, f, "scenario")
    deep = tmp_path / "deep.yaml"
    deep.write_text("a: " + "[" * (limits.MAX_YAML_DEPTH - 1) + "]" * (limits.MAX_YAML_DEPTH - 1) + "\n")
    assert _refused(read_yaml, deep, "scenario") is None
    deep.write_text("a: " + "[" * limits.MAX_YAML_DEPTH + "]" * limits.MAX_YAML_DEPTH + "\n")
    assert "nesting deeper than 32 levels" in _refused(read_yaml, deep, "scenario")
    # the launcher's options: each range's two ends taken, just past them refused
    base = dict(step_timeout=10.0, startup_timeout=60.0, grace=3.0, domain_id=None)
    for name, (lo, hi) in limits.LAUNCH_TIMEOUTS.items():
        for v in (lo, hi):
            assert _refused(check_options, argparse.Namespace(**dict(base, **{name: v}))) is None
        for v in (lo * 0.999, hi * 1.001):
            assert "must be" in _refused(check_options, argparse.Namespace(**dict(base, **{name: v})))
    assert check_options(argparse.Namespace(**dict(base, domain_id=str(limits.MAX_DOMAIN_ID)))) == 232
    assert "must be in 0..232, got 233" in _refused(check_options, argparse.Namespace(**dict(base, domain_id="233")))


def test_magnitudes_at_their_range_are_taken_and_just_past_it_refused():
    """MAGNITUDE_RANGE (1e-100, 1e100) closed at both ends, zero aside: the ends themselves, of
    either sign, are taken; one ulp outside is refused, naming the bound; so is the same through a
    scenario value (a gain)."""
    import math

    from blf_core.scenario.config import load_scenario

    lo, hi = limits.MAGNITUDE_RANGE
    for v in (lo, -lo, hi, -hi, 0.0, 1.0):
        assert limits.magnitude_problem(v) is None, v
    assert "less than 1e-100" in limits.magnitude_problem(math.nextafter(lo, 0.0))
    assert "less than 1e-100" in limits.magnitude_problem(-math.nextafter(lo, 0.0))
    assert "more than 1e+100" in limits.magnitude_problem(math.nextafter(hi, math.inf))
    s1 = ROOT / "config" / "s1_distributed.yaml"
    assert _refused(load_scenario, s1, [f"gains.k1={lo!r}"]) is None
    assert "less than 1e-100" in _refused(load_scenario, s1, [f"gains.k1={math.nextafter(lo, 0.0)!r}"])
