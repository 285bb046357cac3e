"""The node plan of a swarm run: which processes, their names, namespaces and parameters.

One place decides it for both ways of starting a swarm: ``blf-launch`` turns
every :class:`NodeSpec` into a command line (:func:`command`), and
``launch/swarm.launch.py`` into a ``launch_ros.actions.Node`` (the same package,
executable, namespace and parameters). No rclpy and no ``launch`` here, so the
plan is tested where neither runs.

The parameters every node of a run shares go into one ROS 2 parameter file
(``RUN_DIR/params.yaml``, :func:`shared_parameters`); a node's own ones are
``NodeSpec.parameters``.
"""

import datetime
import math
import os
import pathlib
from collections import namedtuple

import yaml

from blf_core.control import checker
from blf_core.scenario import config as cfg
from blf_core.errors import ConfigError
from blf_core.record.store import prepare_dir
from blf_ros.identity import new_run_id

NodeSpec = namedtuple("NodeSpec", "name package executable module namespace arguments parameters")
"""One process of the run.

name : str            the process's name (logs/<name>.log) and, where it hosts one node, the node's
package, executable   what ``ros2 run`` / launch_ros start (``ros2 run <package> <executable>``)
module : str          the same program as ``python -m <module>`` (what blf-launch runs)
namespace : str       the node's namespace (``-r __ns:=``)
arguments : list      program arguments before ``--ros-args``
parameters : dict     the node's own parameters (besides the shared parameter file)
"""


def shared_parameters(scn, scenario, run_id, step_timeout, overrides=(), use_sim_time=False):
    """The ``/**: ros__parameters:`` mapping every node of the run reads.

    Parameters
    ----------
    scn : blf_core.scenario.config.Scenario
        The validated scenario (its topology is written out, validated, with float weights).
    scenario : str
        The scenario file the nodes load (absolute path).
    run_id : int
        The run's identity (blf_ros.identity).
    step_timeout : float
        s a node waits for a message.
    overrides : sequence of str
        KEY=VALUE overrides, as ``blf-run --set``.
    use_sim_time : bool
        Every node's clock follows ``/clock`` (ROS's standard parameter; the results do not
        depend on it).
    """
    p = {
        "run_id": int(run_id),
        "scenario": str(scenario),
        "step_timeout": float(step_timeout),
        "topology": scn.graph.to_dict(),
    }
    if overrides:
        p["overrides"] = list(overrides)
    if use_sim_time:
        p["use_sim_time"] = True
    return {"/**": {"ros__parameters": p}}


Run = namedtuple("Run", "scenario run_dir params_file run_id")
"""A prepared run: the validated Scenario, its run directory, the shared parameter file, its run id."""


def prepare_run(
    scenario, topology=None, sets=(), out=None, step_timeout=10.0, force=False, use_sim_time=False, check=None
):
    """Validate a run and prepare its directory, before any node starts.

    Loads the scenario (a file, or a name installed with blf_sim: blf_ros.share) with
    *topology* (likewise) and the ``--set`` overrides *sets*, checks the t = 0 barriers
    (refused unless *force*), calls *check* (the caller's own checks of the scenario, raising
    ConfigError) if given, and only then creates the run directory *out* (default
    ``runs/<scenario>-<time>``; an existing one must be empty) with its ``logs/``, draws
    the run id and writes ``params.yaml`` (:func:`shared_parameters`).

    Returns
    -------
    Run

    Raises
    ------
    ConfigError (a BlfError) naming the problem: bad input, a barrier violated at t = 0,
    a run directory that exists or cannot be made.
    """
    from blf_ros.share import find_scenario, find_topology

    topo = find_topology(topology) if topology else None
    scn = cfg.load_scenario(find_scenario(scenario), sets, topology=topo, require_mode="distributed")
    if scn.timing.mode == "async":
        raise ConfigError(
            "timing.mode: 'async' is the offline engine's (blf-run --timing async); the ROS swarm runs "
            "the same protocol in real time as 'realtime' (blf-launch --timing realtime)"
        )
    fail = checker.first_failure(checker.check(scn))
    if fail and not force:
        raise ConfigError(f"refusing to run: {fail} (blf-check shows every barrier; --force runs anyway)")
    if check is not None:
        check(scn)
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = pathlib.Path(out or f"runs/{scn.name}-{stamp}").resolve()
    try:
        if run_dir.is_dir() and any(run_dir.iterdir()):
            raise ConfigError(f"--out {run_dir} exists and is not empty")
        prepare_dir(run_dir)
        (run_dir / "logs").mkdir(exist_ok=True)
        run_id = new_run_id()  # every node acts only on messages of this run (blf_ros.interface)
        pfile = run_dir / "params.yaml"
        pfile.write_text(
            yaml.safe_dump(
                shared_parameters(scn, pathlib.Path(scn.source).resolve(), run_id, step_timeout, sets, use_sim_time),
                sort_keys=False,
            )
        )
    except OSError as exc:  # e.g. a path component too long for the file system
        raise ConfigError(f"--out {run_dir}: {exc.strerror or exc}") from None
    return Run(scn, run_dir, pfile, run_id)


AUTO_AGENT_PROCESSES_PER_CORE = 1
"""Real time, ``--agents-per-process auto``: agent processes per core beyond the simulator's."""
AUTO_TICKS_PER_PROCESS = 2000
"""Real time, ``--agents-per-process auto``: agent ticks a second one process hosts at most (20
agents at 100 Hz: on the 2-core VM one process of 20 agents took 0.75-0.9 of a core, of 30
agents all of one, and lost ticks; docs/PERFORMANCE.md)."""


def usable_cores():
    """The cores this process may run on (its CPU affinity; os.cpu_count() where there is none)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def auto_grouping(scn, cores):
    """The agents per process that ``--agents-per-process auto`` picks for *scn* on *cores* cores,
    and why (a phrase the launcher prints).

    One process per agent (what a deployment is) in the lockstep (its rate is measured that way,
    docs/PERFORMANCE.md), with kills and starts (timing.faults: the launcher kills processes), and in
    real time while the agents and the simulator fit the cores one process each. Beyond, real time
    groups the agents into ``max(1, cores - 1) * AUTO_AGENT_PROCESSES_PER_CORE`` processes, more
    where one would host more than AUTO_TICKS_PER_PROCESS ticks a second: a process costs the
    middleware's threads and its share of every reliable link's discovery and heartbeats whatever
    it hosts, so that on 2 cores one process per agent took 0.13-0.14 s of CPU a second per agent
    and held 100 Hz only to N = 3, where one process for all took 0.04-0.05 s per agent and held it
    to N = 10-20 (docs/PERFORMANCE.md, "Real time against N").
    """
    n = scn.graph.n
    if scn.timing.mode != "realtime":
        return 1, "one per agent (lockstep)"
    if any(e[0] != "graph" for e in scn.timing.faults):
        return 1, "one per agent (kills and starts act on processes)"
    if n + 1 <= cores:
        return 1, f"one per agent ({n} agents and the simulator on {cores} cores)"
    rate = float(scn.timing.control_rate)
    procs = max(max(1, cores - 1) * AUTO_AGENT_PROCESSES_PER_CORE, math.ceil(n * rate / AUTO_TICKS_PER_PROCESS))
    k = -(-n // min(procs, n))
    return k, f"{k} per process ({-(-n // k)} agent processes for {n} agents at {rate:g} Hz on {cores} cores)"


def swarm_plan(
    scn, run_dir, *, mcap=True, startup_timeout=60.0, force=False, agents_per_process=1, mission=None, commands=True
):
    """The processes of a run of *scn* writing its record into *run_dir*, in start order.

    The recorder first (``mcap``), then the simulator, then the agents: one process
    per agent in its namespace ``/<name>`` (``topology.names``), or with
    *agents_per_process* K > 1, K agent nodes per process (``--agents``; their
    namespaces set by the nodes themselves). *mission*: a mission file the simulator flies;
    *commands*: whether it offers /swarm/command.
    """
    run_dir = str(run_dir)
    out = []
    if mcap:
        out.append(
            NodeSpec("blf_bag", "blf_sim", "bag", "blf_sim.bag_node", "/", [], {"mcap_file": f"{run_dir}/run.mcap"})
        )
    out.append(
        NodeSpec(
            "blf_sim",
            "blf_sim",
            "sim",
            "blf_sim.sim_node",
            "/",
            [],
            {
                "out_dir": run_dir,
                "startup_timeout": float(startup_timeout),
                "wait_for_recorder": bool(mcap),
                "force": bool(force),
                **({"mission_file": str(mission)} if mission else {}),
                **({} if commands else {"commands": False}),
            },
        )
    )
    ids = list(scn.graph.agent_ids)
    k = int(agents_per_process)
    for group in (ids[s : s + k] for s in range(0, len(ids), k)):
        if k == 1:
            a = group[0]
            out.append(
                NodeSpec(
                    f"blf_agent_{a}",
                    "blf_agent",
                    "agent",
                    "blf_agent.agent_node",
                    "/" + scn.graph.name(a),
                    [],
                    {"agent_id": a},
                )
            )
        else:
            out.append(
                NodeSpec(
                    f"blf_agents_{group[0]}-{group[-1]}",
                    "blf_agent",
                    "agent",
                    "blf_agent.agent_node",
                    "/",
                    ["--agents", ",".join(str(a) for a in group)],
                    {},
                )
            )
    return out


def _value(v):
    """A parameter value as ``-p name:=value`` reads it (YAML)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def command(spec, python, params_file):
    """The command line of *spec*: ``python -m module ARGS --ros-args --params-file F -r __ns:=NS -p ...``."""
    cmd = [python, "-m", spec.module, *spec.arguments, "--ros-args", "--params-file", str(params_file)]
    if spec.namespace != "/":
        cmd += ["-r", f"__ns:={spec.namespace}"]
    for name, v in spec.parameters.items():
        cmd += ["-p", f"{name}:={_value(v)}"]
    return cmd
