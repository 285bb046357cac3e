"""The run record's columns (docs/RUN_RECORD.md) hold what their names say: a short offline run
replayed step by step through the public interfaces (Plant, Swarm / CentralizedController,
the trajectory, truth_terms) and compared with timeseries.csv column by column by name."""

import numpy as np
import pytest

from blf_core import kernels as kn
from blf_core.control.centralized import CentralizedController
from blf_core.scenario.config import load_scenario
from blf_core.control.distributed import Swarm
from blf_core.model.dynamics import Plant, rotor_thrusts
from blf_core.engine import run
from blf_core.protocol.stepping import truth_terms

from helpers import ROOT


@pytest.mark.parametrize("name", ["s1_distributed", "s2_centralized"])
def test_record_columns_replayed(tmp_path, name):
    scn = load_scenario(ROOT / f"config/{name}.yaml", ["horizon=0.05"])
    m = run(scn, tmp_path / "run", progress=False)
    assert m["completed"]
    data = np.genfromtxt(tmp_path / "run" / "timeseries.csv", delimiter=",", names=True)
    K = scn.steps
    assert len(data) == K + 1
    plant = Plant(scn.x0, scn.params)
    if scn.mode == "distributed":
        sw = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
    else:
        ctrl = CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
    for k in range(K + 1):
        row = data[k]
        t = k * scn.dt
        x = plant.x.copy()
        pd, vd, ad = scn.trajectory(t)
        if scn.mode == "distributed":
            U, D = sw(k, np.ascontiguousarray(x), pd, vd, ad)
            U = U.copy()
            diag = [
                {
                    "x5d": D[i, kn.D_X5D : kn.D_X5D + 3],
                    "ab5": D[i, kn.D_AB5],
                    "sat": D[i, kn.D_SAT],
                    "est": D[i, [kn.D_AB1, kn.D_AE1, kn.D_AB3, kn.D_AE3]],
                    "alpha2": D[i, kn.D_ALPHA2],
                    "alpha4": D[i, kn.D_ALPHA4 : kn.D_ALPHA4 + 2],
                }
                for i in range(scn.n)
            ]
        else:
            U, d = ctrl(k, x.copy())
            diag = [
                {
                    "x5d": d["x5d"][i],
                    "ab5": d["ab5"][i],
                    "sat": float(d["saturated"][i]),
                    "est": [d["ab1"], d["ae1"], d["ab3"], d["ae3"]],
                    "alpha2": d["alpha2"][i],
                    "alpha4": d["alpha4"][i],
                }
                for i in range(scn.n)
            ]
        tr = truth_terms(scn, k, x)
        assert (row["t"], row["step"]) == (pytest.approx(t, abs=1e-12), k)
        assert [row["ab1"], row["ae1"], row["ab3"], row["ae3"]] == [tr["ab1"], tr["ae1"], tr["ab3"], tr["ae3"]]
        for i, a in enumerate(scn.graph.agent_ids):
            c = lambda n: row[f"{n}_{a}"]  # noqa: E731
            assert [c(n) for n in ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")] == list(x[i])
            assert [c("xd"), c("yd"), c("zd")] == list(pd[i]) and [c("vxd"), c("vyd"), c("vzd")] == list(vd[i])
            assert [c("u1"), c("tau_phi"), c("tau_theta"), c("tau_psi")] == list(U[i])
            dg = diag[i]
            assert [c("phid"), c("thetad"), c("psid")] == list(dg["x5d"])
            assert c("ab5") == dg["ab5"] and c("saturated") == dg["sat"]
            assert [c("ab1_est"), c("ae1_est"), c("ab3_est"), c("ae3_est")] == list(dg["est"])
            assert [c("alpha2"), c("alpha4x"), c("alpha4y")] == [dg["alpha2"], *dg["alpha4"]]
            assert [c("alpha2_true"), c("alpha4x_true"), c("alpha4y_true")] == [
                tr["alpha2"][i],
                tr["alpha4"][i, 0],
                tr["alpha4"][i, 1],
            ]
            p = scn.params[i]
            f = rotor_thrusts(U[i : i + 1], p.lift_coefficient, p.drag_coefficient, p.arm)[0]
            assert c("rotor_max") == pytest.approx(f.max(), rel=1e-12)
            assert c("rotor_min") == pytest.approx(f.min(), rel=1e-12)
            assert c("rotors_clipped") == np.sum((f < 0) | (f > p.rotor_limit))
        plant.step(U, scn.dt)


def test_every_column_has_a_unit_and_a_description(tmp_path):
    import json

    run(load_scenario(ROOT / "config/s1_distributed.yaml", ["horizon=0.02"]), tmp_path, progress=False)
    cols = json.loads((tmp_path / "columns.json").read_text())
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert list(cols) == header and len(header) == 6 + 3 * 40
    missing = [c for c, v in cols.items() if not v["unit"] or not v["description"]]
    assert missing == []
