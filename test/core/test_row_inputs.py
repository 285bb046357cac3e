"""The two forms of the per-row alpha filters' inputs (Table 1 steps 3, 5): the paper's,
where agent i forms a neighbour's input [M_i]_lj e_j with its own matrix M_i, and the
sum-preserving one, where every agent publishes its own [M_j]_lj e_j (one step late).

The property that tells them apart is eq. (1)'s invariant: on an undirected graph the
difference terms cancel in the sum over the agents, so sum_m q_{m,l} stays at its start, 0,
and each row's output converges to the mean of the inputs. With the paper's form the inputs
that two agents attribute to the same node differ while their estimates differ, and the
sum drifts (docs/DERIVATIONS.md, "A bias of Table 1")."""

import json

import numpy as np
import pytest

from blf_core import kernels as kn
from blf_core.scenario.config import ConfigError, load_scenario
from blf_core.control.distributed import Swarm
from blf_core.model.dynamics import Plant
from blf_core.engine import run
from blf_core.record.store import Record

from helpers import ROOT


def row_sums(scn, rows, seconds):
    """max over rows l and steps of |sum_m q_{m,l}| (alpha_2 and alpha_4 filters), and the
    largest |q| seen, along the closed loop of *scn* for *seconds*."""
    sw = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt, rows=rows)
    plant = Plant(scn.x0, scn.params)
    n = scn.n
    worst = big = 0.0
    for k in range(round(seconds / scn.dt)):
        U, _ = sw(k, plant.x, *scn.trajectory(k * scn.dt))
        q = sw.S[:, kn.S_QA2 : kn.s_rows(n)]
        worst = max(worst, float(np.max(np.abs(q.sum(axis=0)))))
        big = max(big, float(np.max(np.abs(q))))
        plant.step(U, scn.dt)
    return worst, big


@pytest.mark.parametrize("name", ["s1_distributed_tuned", "s2_distributed_tuned"])
def test_the_sum_preserving_form_keeps_the_sum_of_every_row_at_zero(name):
    scn = load_scenario(ROOT / f"config/{name}.yaml")
    kept, big_kept = row_sums(scn, "sum_preserving", 3.0)
    drift, big = row_sums(scn, "paper", 3.0)
    assert big_kept > 1e-3 and big > 1e-3  # the filters are far from idle
    assert kept < 1e-12 * max(1.0, big_kept) * scn.n * 100  # rounding only
    assert drift > 1e-6  # the paper's form: the sum moves


def test_the_sum_preserving_form_removes_the_alpha2_bias(tmp_path):
    """Scenario 2 with the tuned gains: the paper's form keeps a bias of alpha_2 (its estimate
    against the centralized formula with the true margins) and a steady-state error of about
    2 cm; the sum-preserving form brings the estimate to the true value and the error below
    1 mm, the same gains (its start-up spike is clipped by the rotor limits: docs/DERIVATIONS.md)."""
    out = {}
    for rows in ("paper", "sum_preserving"):
        d = tmp_path / rows
        m = run(
            load_scenario(ROOT / "config/s2_distributed_tuned.yaml", [f"consensus.row_inputs={rows}"]),
            d,
            progress=False,
        )
        assert m["completed"]
        r = Record(d)
        err = np.abs(r.agent("alpha2") - r.agent("alpha2_true"))[-1].max()
        out[rows] = (err, m["steady_state_error_m"]["mean"])
        assert json.loads((d / "metrics.json").read_text())["completed"]
        assert r.config["consensus"] == {"row_inputs": rows}
    assert out["paper"][0] > 1e-3 and out["paper"][1] > 5e-3
    assert out["sum_preserving"][0] < 1e-5 and out["sum_preserving"][1] < 1e-3


def test_a_bad_row_input_form_is_named():
    for bad, words in (
        ("consensus.row_inputs=shared", ["consensus.row_inputs", "'shared'", "sum_preserving"]),
        ("consensus.rows=paper", ["consensus", "unknown key", "rows"]),
    ):
        with pytest.raises(ConfigError) as e:
            load_scenario(ROOT / "config/s1_distributed.yaml", [bad])
        assert all(w in str(e.value) for w in words), str(e.value)
    assert load_scenario(ROOT / "config/s1_distributed.yaml").row_inputs == "paper"


def test_the_t0_check_takes_the_scenarios_form():
    """blf-check's x5d(0) (the attitude condition, the sweep's initial attitudes) is the step-0
    control of the scenario's own form: the engine's step-0 x5d in both forms, and they differ."""
    from blf_core.control.checker import desired_attitude

    got = {}
    for rows in ("paper", "sum_preserving"):
        scn = load_scenario(ROOT / "config/s2_distributed_tuned.yaml", [f"consensus.row_inputs={rows}"])
        x5d, _ = desired_attitude(scn)
        sw = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt, rows=rows)
        _, D = sw(0, scn.x0, *scn.trajectory(0.0))
        np.testing.assert_array_equal(x5d, D[:, kn.D_X5D : kn.D_X5D + 3])
        got[rows] = x5d
    assert np.max(np.abs(got["paper"] - got["sum_preserving"])) > 1e-3
