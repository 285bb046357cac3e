"""blf-check at the boundary: a start exactly on a barrier (value == bound, in exact binary
arithmetic) is infeasible, and one ulp inside it is feasible, for every barrier of the checker
(Theorems 1-2, the attitude barrier, the distributed estimates at t = 0). The runners refuse it."""

import numpy as np
import pytest
import yaml

from blf_core.control import checker
from blf_core.scenario.config import Scenario

UP = lambda v: float(np.nextafter(v, np.inf))  # noqa: E731   one ulp more


def raw(n=4, e1=None, e3=None, x5=None, weights=None, yaw=0.0, **gains):
    """An n-agent path scenario hovering at (0, 0, 0) + offsets; the agents start at the desired
    points plus the given errors (exact binary values), at rest."""
    off = [[2.0 * i, 0.0, 1.0] for i in range(n)]
    e1 = np.zeros(n) if e1 is None else np.asarray(e1, float)
    e3 = np.zeros((n, 2)) if e3 is None else np.asarray(e3, float)
    g = dict(kb1=4.0, ke1=4.0, kb3=4.0, ke3=4.0, kb5=0.5, k1=1.0, k2=1.0, k3=1.0, k4=1.0, k5=1.0, k6=1.0)
    g.update(gains)
    edges = [x for i in range(1, n) for x in (i, i + 1)]
    return {
        "name": "boundary",
        "dt": 0.01,
        "horizon": 0.1,
        "topology": {"agent_ids": list(range(1, n + 1)), "edges": edges, "weights": weights or [1.0] * (n - 1)},
        "trajectory": {"path": {"x": {"offset": 0.0}}, "offsets": off, "yaw": yaw},
        "initial": {
            "X1": [1.0 + float(e) for e in e1],
            "X3": [float(v) for i in range(n) for v in (off[i][0] + e3[i, 0], e3[i, 1])],
            "x5": x5 or [0.0, 0.0, 0.0],
        },
        "gains": g,
    }


def verdict(r, mode, name, who):
    conds = checker.check(Scenario(r, mode=mode), mode)
    hit = [c for c in conds if c.name == name and c.who == who]
    assert len(hit) == 1, [(c.name, c.who) for c in conds]
    return hit[0], conds


E1 = [0.5, 0.0, 0.0, 0.0]
E3 = [[0.5, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
CASES = [
    # (mode, condition, who, scenario on the barrier, the gain to move one ulp outward)
    ("centralized", "||E1||^2 < kb1^2", "swarm", dict(e1=E1, kb1=0.5), "kb1"),  # 0.25 = 0.25
    ("centralized", "E1^T L E1 < ke1^2", "swarm", dict(e1=E1, ke1=0.5), "ke1"),  # L_11 = 1
    ("centralized", "||E3||^2 < kb3^2", "swarm", dict(e3=E3, kb3=0.5), "kb3"),
    ("centralized", "E3^T (L x I2) E3 < ke3^2", "swarm", dict(e3=E3, ke3=0.5), "ke3"),
    (
        "centralized",
        "||e5i||^2 < kb5^2",
        "agent 1",
        dict(x5=[[0.5, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]], kb5=0.5),
        "kb5",
    ),
    # yaw error against a non-zero psi_d: 0.75 - 0.25 = 0.5 exactly
    (
        "centralized",
        "||e5i||^2 < kb5^2",
        "agent 2",
        dict(x5=[[0, 0, 0.25], [0, 0, 0.75], [0, 0, 0.25], [0, 0, 0.25]], yaw=0.25, kb5=0.5),
        "kb5",
    ),
    (
        "distributed",
        "||e5i||^2 < kb5^2",
        "agent 4",
        dict(x5=[[0, 0, 0.25], [0, 0, 0.25], [0, 0, 0.25], [0, 0, 0.75]], yaw=0.25, kb5=0.5),
        "kb5",
    ),
    (
        "distributed",
        "||e5i||^2 < kb5^2",
        "agent 3",
        dict(x5=[[0, 0, 0], [0, 0, 0], [0, 0.5, 0], [0, 0, 0]], kb5=0.5),
        "kb5",
    ),
    ("distributed", "N e1i^2 < kb1^2 (a_b1i > 0)", "agent 1", dict(e1=E1, kb1=1.0), "kb1"),  # 4 * 0.25 = 1
    (
        "distributed",
        "(N/2) r_ae1i < ke1^2 (a_e1i > 0)",
        "agent 1",
        dict(e1=E1, ke1=1.0, weights=[2.0, 1.0, 1.0]),
        "ke1",
    ),  # 2 * 2 * 0.25
    ("distributed", "N |e3i|^2 < kb3^2 (a_b3i > 0)", "agent 1", dict(e3=E3, kb3=1.0), "kb3"),
    (
        "distributed",
        "(N/2) r_ae3i < ke3^2 (a_e3i > 0)",
        "agent 1",
        dict(e3=E3, ke3=1.0, weights=[2.0, 1.0, 1.0]),
        "ke3",
    ),
]


@pytest.mark.parametrize("mode,name,who,kw,gain", CASES, ids=[f"{c[0]}:{c[1]}" for c in CASES])
def test_a_start_on_the_barrier_is_infeasible_and_one_ulp_inside_is_feasible(mode, name, who, kw, gain):
    r = raw(**kw)
    c, conds = verdict(r, mode, name, who)
    assert c.value == c.bound, (c.value, c.bound)  # exactly on the barrier
    assert not c.ok and c.margin == 0.0
    fail = checker.first_failure(conds)
    assert fail is not None and name in fail and who in fail
    assert "VIOLATED" in checker.format_table([c])
    r["gains"][gain] = UP(r["gains"][gain])  # one ulp inside
    c, conds = verdict(r, mode, name, who)
    assert c.ok and c.margin > 0
    # (the other conditions need not hold one ulp from a barrier: 1 / margin ~ 1e16 in the laws)


@pytest.mark.parametrize("mode", ["centralized", "distributed"])
def test_runners_refuse_a_start_on_the_barrier(tmp_path, mode):
    from blf_core.engine import run
    from blf_core.engine.common import InfeasibleStart

    r = raw(e1=E1, kb1=0.5 if mode == "centralized" else 1.0)
    with pytest.raises(InfeasibleStart, match="start outside the barrier"):
        run(Scenario(r, mode=mode), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(dict(r, mode=mode)))
    from blf_core.tools.cli import check_main

    assert check_main([str(p)]) == 1  # blf-check: infeasible
