"""The compiled kernels (blf_core.kernels) against the numpy reference forms, compiled
against interpreted, and the offline engine's one-call swarm step against the per-agent
interface the ROS nodes use."""

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from blf_core import kernels as kn
from blf_core.control.centralized import position_terms
from blf_core.scenario.config import Scenario, load_scenario
from blf_core.control.distributed import Agent, Swarm
from blf_core.model.dynamics import Plant
from blf_core.protocol.stepping import truth_terms
from blf_core.errors import BarrierViolation
from blf_core.params import QuadParams
from blf_core.control.reference import ReferenceAgent, plant_step

from helpers import ROOT, assert_swarm_equals_agents


def scenario(name, sets=()):
    return load_scenario(ROOT / f"config/{name}.yaml", list(sets))


def uneven(n):
    """An N-agent helix on a path plus two chords, with uneven weights and parameters."""
    from blf_core.scenario.generated import helix_line

    raw = helix_line(n, 0.01, 300)
    raw["topology"]["edges"] += [1, n, 2, n - 1]
    raw["topology"]["weights"] = [1.0 + 0.1 * k for k in range(len(raw["topology"]["edges"]) // 2)]
    raw["params"] = [{"mass": 1.47 + 0.05 * i} for i in range(n)]
    return Scenario(raw, mode="distributed")


CASES = [
    lambda: scenario("s1_distributed", ["horizon=6"]),
    lambda: scenario("s2_distributed", ["horizon=6"]),
    lambda: scenario("helix4_distributed", ["horizon=6"]),
    lambda: uneven(7),
]


@pytest.mark.parametrize("rows", ["paper", "sum_preserving"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_agent_kernel_equals_the_numpy_reference_along_a_run(case, rows):
    """Kernel Agents and ReferenceAgents are fed the same states at every step (those of the
    closed loop under the kernel's controls); controls and diagnostics agree to rounding, in
    both forms of the per-row filters' inputs."""
    scn = CASES[case]()

    def mk(cls):
        return [
            cls(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt, rows=rows)
            for i, a in enumerate(scn.graph.agent_ids)
        ]

    fast, ref = mk(Agent), mk(ReferenceAgent)
    plant = Plant(scn.x0, scn.params)
    for k in range(scn.steps):
        x = plant.x
        out = []
        for agents in (fast, ref):
            msgs = {a.id: a.publish(k, x[a.i]) for a in agents}
            u = np.array([a.control({j: msgs[j] for j in a.nbr_ids}) for a in agents])
            out.append((u, [a.last for a in agents]))
        (uf, df), (ur, dr) = out
        np.testing.assert_allclose(uf, ur, rtol=1e-9, atol=1e-12, err_msg=f"step {k}")
        for a, b in zip(df, dr):
            for key in ("ab1", "ae1", "ab3", "ae3", "alpha2", "alpha4", "x5d", "ab5"):
                np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-12, err_msg=f"{key} step {k}")
            assert a["saturated"] == b["saturated"]
        plant.step(uf, scn.dt)


def test_plant_kernel_equals_the_numpy_rk4():
    rng = np.random.default_rng(1)
    params = [QuadParams(mass=1.2 + 0.1 * i) for i in range(4)] + [QuadParams(lift_coefficient=0.0)]
    x0 = rng.normal(size=(5, 12)) * [2, 2, 2, 1, 1, 1, 0.3, 0.3, 1, 1, 1, 1]
    a, b = Plant(x0, params), Plant(x0, params)
    for _ in range(50):
        u = np.column_stack([rng.uniform(10, 20, 5), rng.normal(size=(5, 3)) * 0.05])
        a.step(u, 0.01)
        b.x = plant_step(b.x, u, 0.01, b.pa)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)


def test_truth_kernel_equals_position_terms():
    scn = uneven(7)
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = np.zeros((7, 12))
        x[:, 0:3] = rng.normal(size=(7, 3)) * 0.1
        pd, vd = np.zeros((7, 3)), rng.normal(size=(7, 3))
        t = truth_terms(scn, 0, x, pd, vd)
        pt = position_terms(scn.graph, scn.gains, x[:, 2], x[:, 0:2])
        assert "ME1" in pt and "ME3" in pt  # inside every barrier
        for k in ("ab1", "ae1", "ab3", "ae3"):
            np.testing.assert_allclose(t[k], pt[k], rtol=1e-12)
        g = scn.gains
        np.testing.assert_allclose(t["alpha2"], vd[:, 2] - g.k1 * pt["ab1"] * pt["ae1"] * pt["ME1"], rtol=1e-11)
        np.testing.assert_allclose(t["alpha4"], vd[:, 0:2] - g.k3 * pt["ab3"] * pt["ae3"] * pt["ME3"], rtol=1e-11)
    far = np.zeros((7, 12))
    far[:, 2] = 100.0  # outside kb1: margins only, no alpha
    t = truth_terms(scn, 0, far, np.zeros((7, 3)), np.zeros((7, 3)))
    assert t["ab1"] < 0 and "alpha2" not in t


@pytest.mark.parametrize("rows", ["paper", "sum_preserving"])
def test_swarm_step_equals_the_per_agent_interface_bit_for_bit(rows):
    """The offline engine's one-call step (Swarm) gives exactly the numbers of the Agent
    publish/control interface the ROS agent nodes call: the ROS-equals-offline promise."""
    for scn in (scenario("s1_distributed", ["horizon=3"]), uneven(7)):
        assert_swarm_equals_agents(scn, rows)


@pytest.mark.skipif(not kn.JIT, reason="numba is not installed: the kernels already run interpreted")
def test_compiled_kernels_equal_the_interpreted_ones_bit_for_bit(tmp_path):
    """BLF_JIT=0 runs the same kernel source as plain Python: the record is the same bytes."""
    runs = {}
    for jit in ("1", "0"):
        out = tmp_path / f"jit{jit}"
        env = dict(os.environ, BLF_JIT=jit)
        r = subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from blf_core.tools.cli import run_main; sys.exit(run_main())",
                str(ROOT / "config/s1_distributed.yaml"),
                "--set",
                "horizon=1",
                "--out",
                str(out),
                "--no-report",
                "--no-progress",
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        runs[jit] = (out / "timeseries.csv").read_text()
    assert runs["1"] == runs["0"]


def test_kernel_faults_raise_the_named_exceptions():
    scn = scenario("s1_distributed")
    ag = [
        Agent(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt) for i, a in enumerate(scn.graph.agent_ids)
    ]
    x = np.array(scn.x0, dtype=float)
    x[:, 2] += 7.0  # all 7 m too high, as a formation: only a_b1 < 0
    msgs = {a.id: a.publish(0, x[a.i]) for a in ag}
    before = ag[1].S.copy()
    with pytest.raises(
        BarrierViolation,
        match=r"agent 2: barrier margin a_b1 \(distributed estimate\) = .* <= 0 "
        r"at step 0",
    ):
        ag[1].control({j: msgs[j] for j in ag[1].nbr_ids})
    assert np.array_equal(ag[1].S, before)  # a failed step leaves the state as it was
    swarm = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
    pd, vd, ad = scn.trajectory(0.0)
    with pytest.raises(BarrierViolation, match=r"agent \d: barrier margin a_b1"):
        swarm(0, x, pd, vd, ad)


WARM_CHECK = """
import sys, pathlib, tempfile
import numpy as np
sys.path[:0] = sys.argv[1:]                    # test/core and test/ (helpers)
from test_kernels import ROOT, uneven
from blf_ros import wire as bw
from blf_core import kernels as kn
from blf_core.scenario.config import load_scenario
from blf_core.control.distributed import Agent
from blf_core.engine import run
names = ["agent_publish", "agent_control", "swarm_control", "rk4_step", "rotor_stats", "truth", "state_fault",
         "resolvent_columns"]
kn.warm_up()
before = {n: list(getattr(kn, n).signatures) for n in names}
with tempfile.TemporaryDirectory() as d:
    for mode in ("distributed", "centralized"):
        run(load_scenario(ROOT / "config/s1_distributed.yaml", ["horizon=0.05"], mode), pathlib.Path(d) / mode,
            progress=False)
scn = uneven(5)
agents = [Agent(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt)
          for i, a in enumerate(scn.graph.agent_ids)]
wire = bw.consensus_wire(scn.n)
sent = {}
for a in agents:                               # the agent node's path: Wire bytes in and out
    x = bw.STATE_WIRE.decode(bw.STATE_WIRE.encode(0.0, 0, a.id, scn.x0[a.i]))[2]
    sent[a.id] = wire.encode(0.0, 0, a.id, a.publish_row(0, x)[kn.M_E1:kn.M_E1 + wire.size])
for a in agents:
    a.control_rows([wire.decode(sent[j])[2] for j in a.nbr_ids])
    a.resolvent_columns(np.ones(scn.n))
after = {n: list(getattr(kn, n).signatures) for n in names}
new = {n: [s for s in after[n] if s not in before[n]] for n in names}
print({n: [str(s) for s in v] for n, v in new.items() if v} or "OK")
"""


@pytest.mark.skipif(not kn.JIT, reason="numba is not installed: nothing is compiled")
def test_warm_up_compiles_every_signature_the_engine_and_the_nodes_use():
    """The nodes call kernels.warm_up before they connect; if a run then passed other array
    types (layout, read-only, dtype), numba would compile inside the lockstep's first step.
    In a fresh process, so that no earlier test has compiled anything."""
    r = subprocess.run(
        [sys.executable, "-c", WARM_CHECK, str(pathlib.Path(__file__).parent), str(pathlib.Path(__file__).parents[1])],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "OK", r.stdout


def test_packed_gains_follow_config_gains():
    """One gains layout for the agent kernels and truth: the fields of config.Gains, in order."""
    from blf_core.scenario.config import GAIN_NAMES

    scn = scenario("s1_distributed")
    K = kn.pack_gains(scn.gains)
    assert kn.GAIN_FIELDS == tuple(GAIN_NAMES) and K.shape == (kn.GAINS_LEN,)
    for k, name in enumerate(kn.GAIN_FIELDS):
        assert K[k] == getattr(scn.gains, name)
    P = Agent(1, scn.graph, scn.gains, scn.params[0], scn.trajectory, scn.dt).P
    assert np.array_equal(P[kn.P_GAINS : kn.P_GAINS + kn.GAINS_LEN], K)


CACHE_CHECK = """
import numpy as np
from blf_core.kernels import PLANT_LEN, attitude
out = np.empty(3)
attitude.torques(np.full(12, 0.1), np.full(3, 0.01), 0.02, np.zeros(3), np.zeros(3), 0.0, 1.0, np.ones(PLANT_LEN), out)
print(repr(float(out[2])))
"""


@pytest.mark.skipif(not kn.JIT, reason="numba is not installed: nothing is cached")
@pytest.mark.parametrize("where", ["beside the source", "NUMBA_CACHE_DIR"])
@pytest.mark.slow
def test_editing_one_kernel_module_recompiles_its_callers(tmp_path, where):
    """attitude.torques calls plant.rate_drift: after an edit of plant.py a fresh process must
    not load torques' old cached code (numba alone stamps a cache entry with its own file),
    wherever the cache lies."""
    import shutil

    shutil.copytree(ROOT / "src/blf_core/blf_core", tmp_path / "blf_core", ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    env.pop("NUMBA_CACHE_DIR", None)
    cache = tmp_path / "blf_core/kernels/__pycache__"
    if where == "NUMBA_CACHE_DIR":
        cache = env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")

    def torque():
        r = subprocess.run([sys.executable, "-c", CACHE_CHECK], env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return float(r.stdout)

    before = torque()
    assert any(p.name.startswith("attitude.torques") for p in pathlib.Path(cache).rglob("*.nbi"))
    assert torque() == before  # from the cache
    src = tmp_path / "blf_core/kernels/plant.py"
    text = src.read_text()
    assert "a5 * p * q" in text
    src.write_text(text.replace("a5 * p * q", "2.0 * a5 * p * q"))
    assert torque() != before
