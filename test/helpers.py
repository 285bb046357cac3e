"""Shared test helpers: the repository's paths and the one reader of a record's tables.

Every test file imports from here (test/ is on sys.path, see conftest.py) rather than
computing its own ROOT or parsing a CSV of the record in its own way.
"""

import pathlib

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
"""The repository's root directory."""
CONFIG = ROOT / "config"
"""The shipped scenarios and topologies."""


def read_table(run_dir, name="timeseries.csv"):
    """The rows of one CSV table of a run record (timeseries.csv, ticks.csv, ...) as a 2-D float
    array, the header line skipped, an empty cell as NaN; a record of one row is still
    (1, columns)."""
    return np.atleast_2d(np.genfromtxt(pathlib.Path(run_dir) / name, delimiter=",", skip_header=1))


def rows_on_disk(run_dir):
    """How many whole rows *run_dir*'s timeseries.csv holds now (after its header line); 0 if none."""
    path = pathlib.Path(run_dir) / "timeseries.csv"
    return max(path.read_bytes().count(b"\n") - 1, 0) if path.exists() else 0


def position_rmse(metrics):
    """The position RMSE of a run's metrics.json, the mean over its agents, m."""
    return metrics["rmse_position_m"]["mean"]


def measured_timing(run_dir):
    """The timing a real-time run measured (its ticks.csv) as offline ``timing.*`` settings: the
    delivery from tick to plant (latency - state age) as its measured quantile function (the
    percentiles 0..100, ``quantiles:``) on the control and the consensus links (the same DDS path
    between two processes), and the ticks' lateness as the half-normal jitter with that mean. The
    state link gets none: the state's age at a tick is the agent's phase plus this lateness, both
    modelled already. A real-time run is one draw of the offline asynchronous engine under these
    settings.

    The quantiles keep the shape of a loaded host's delivery: most messages within a few ms and a
    tail of tens of ms. A normal distribution of the same mean and deviation (what this used
    before) puts a sixth of the controls a deviation above the mean: on a loaded CI host
    (p99 29 ms) that made the offline runs far harsher than the run they model, and one of six
    crossed a_b5 where the real-time run held."""
    import math

    T = read_table(run_dir, "ticks.csv")
    T = T[np.isfinite(T[:, 5])]
    delivery = np.maximum(T[:, 5] - T[:, 4], 0.0)
    q = np.quantile(delivery, np.linspace(0.0, 1.0, 101))
    jitter = float(T[:, 3].mean()) / math.sqrt(2 / math.pi)
    spec = "quantiles:" + ",".join(f"{v:.6f}" for v in q)
    return [f"timing.control_delay={spec}", f"timing.delay={spec}", f"timing.jitter={jitter:.6f}"]


def assert_smooth(series, what, floor=1e-6):
    """*series* (T, ...) sampled every step has no step: each one-step change is at most three times
    the larger of its neighbours' (plus *floor*). A jump of size J between two samples shows as one
    change of J beside changes of (rate x dt); a smooth series' changes vary slowly."""
    d = np.abs(np.diff(np.asarray(series, dtype=float), axis=0))
    if d.shape[0] < 3:
        return
    mid, nb = d[1:-1], np.maximum(d[:-2], d[2:])
    bad = mid > 3.0 * nb + floor
    assert not bad.any(), (what, int(np.argwhere(bad)[0][0]) + 1, float(mid[bad].max()), float(nb[bad][0]))


def delayed(setting, d):
    """A ``timing.*=quantiles:...`` setting of measured_timing with every quantile *d* s later (a
    link that adds a fixed delay to the measured transport)."""
    key, spec = setting.split("=", 1)
    kind, values = spec.split(":", 1)
    assert kind == "quantiles", setting
    return f"{key}={kind}:" + ",".join(f"{float(v) + d:.6f}" for v in values.split(","))


def launch_cmd(scenario, out, *extra, topology=None):
    """The command of ``blf-launch SCENARIO [TOPOLOGY] --out OUT`` on this session's ROS domain with
    a 2 s grace period, then *extra*."""
    import os
    import sys

    return [
        sys.executable,
        "-m",
        "blf_sim.launch",
        str(scenario),
        *([str(topology)] if topology else []),
        "--out",
        str(out),
        "--domain-id",
        os.environ["ROS_DOMAIN_ID"],
        "--grace",
        "2",
        *extra,
    ]


def assert_swarm_equals_agents(scn, rows=None, control=None):
    """Fly *scn* (its horizon) with the offline engine's one-call step (Swarm) and check at every
    step that the Agent publish/control interface the ROS nodes call gives the same controls
    and states bit for bit; *rows*, *control* default to the scenario's."""
    from blf_core.control.distributed import Agent, Swarm
    from blf_core.model.dynamics import Plant

    rows = scn.row_inputs if rows is None else rows
    control = scn.control if control is None else control
    swarm = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt, rows=rows, control=control)
    agents = [
        Agent(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt, rows=rows, control=control)
        for i, a in enumerate(scn.graph.agent_ids)
    ]
    plant = Plant(scn.x0, scn.params)
    for k in range(scn.steps):
        x = plant.x
        pd, vd, ad = scn.trajectory(k * scn.dt)
        U, _ = swarm(k, x, pd, vd, ad)
        msgs = {a.id: a.publish(k, x[a.i]) for a in agents}
        u = np.array([a.control({j: msgs[j] for j in a.nbr_ids}) for a in agents])
        assert np.array_equal(U, u), k
        assert np.array_equal(swarm.S, np.stack([a.S for a in agents])), k
        plant.step(U, scn.dt)
