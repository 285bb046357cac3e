"""``blf-launch`` (what ``scripts/launch_swarm.sh`` runs): the simulator and one
process per agent, per-node logs, progress, a clean stop of every child.

    blf-launch SCENARIO.yaml [TOPOLOGY.yaml] [--out DIR] [--set KEY=VALUE ...]

- validates the scenario and topology (blf_core checks) and the t = 0 barriers
  before anything starts; bad input: one line, exit 2, nothing written;
- starts ``blf_sim`` and one ``blf_agent`` per agent id, each in its own process
  group, logs in ``DIR/logs/<node>.log``, parameters in ``DIR/params.yaml``,
  with a fresh random run id (nodes ignore other runs' messages) in a free
  ROS domain unless ``--domain-id`` names one;
- shows progress; when any node exits with an error, or on Ctrl-C / SIGTERM,
  stops every child: SIGINT, then SIGTERM, then SIGKILL, each after ``--grace``
  seconds (an rclpy process stuck in its executor can ignore SIGTERM), and checks
  that none is left;
- exit code 0 only for a completed run, 3 for a run that lost its swarm (fewer agents heard
  from than ``timing.min_agents``); prints the summary and where the record is.
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

from blf_core.errors import ArgumentParser, EXIT_LOST, SWARM_LOST, BlfError, ConfigError
from blf_core.limits import LAUNCH_TIMEOUTS, MAX_DOMAIN_ID
from blf_core.record.store import rebuild_metrics, write_metrics
from blf_ros.identity import LAUNCHER_PID  # no rclpy: it is loaded by the nodes only

from .plan import auto_grouping, command, prepare_run, swarm_plan, usable_cores
from .processes import group_alive, stop_groups

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
JOIN_REFUSED = "join refused:"
"""What an agent's log says last when its join was refused (blf_core.protocol.asynchronous.JoinRefused)."""


class Child:
    def __init__(self, name, cmd, log_path, env, pass_fds=()):
        self.name = name
        self.log_path = log_path
        # the child writes its log through its own copy of the descriptor: the launcher keeps
        # none (a long run with restarts would hold one per process it ever started)
        with open(log_path, "w") as log:
            self.proc = subprocess.Popen(
                cmd,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
                stdin=subprocess.DEVNULL,
                pass_fds=pass_fds,
            )
        self.pid = self.proc.pid

    def poll(self):
        return self.proc.poll()

    def alive(self):
        return self.proc.poll() is None

    def signal(self, sig):
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            pass

    def describe_exit(self):
        rc = self.proc.returncode
        if rc is None:
            return "running"
        if rc < 0:
            return f"killed by {signal.Signals(-rc).name}"
        return f"exit code {rc}"

    def tail(self, n=5):
        try:
            lines = pathlib.Path(self.log_path).read_text(errors="replace").splitlines()
        except OSError:
            return []
        return lines[-n:]

    def join_refused(self):
        """Whether the child, ended, is an agent whose join was refused (exit 1, the refusal last
        in its log): a started agent, or one its neighbours took for gone while it stalled. It
        stays out and the swarm goes on (the simulator records the refusal)."""
        if self.proc.returncode != 1:
            return False
        if not hasattr(self, "_refused"):
            self._refused = any(JOIN_REFUSED in ln for ln in self.tail(8))
        return self._refused


class FaultSchedule:
    """--kill / --start (timing.faults) carried out on the processes: the simulator writes each
    entry to a pipe at its simulated time (``kill A T_NS`` / ``start A T_NS``); this kills the
    agent's process group (SIGKILL: it tells nobody) or starts a new process of the agent
    (parameter ``incarnation``: it joins the running swarm, blf_core.protocol.membership)."""

    def __init__(self, scn, run_dir, python, params_file, env, say):
        from blf_core.scenario.timing import initial_members

        self.initial = set(initial_members(scn.timing.faults, scn.graph))
        self.run_dir, self.python, self.pfile, self.env, self.say = run_dir, python, params_file, env, say
        self.specs, self.running, self.killed = {}, {}, set()
        self.starts = {}
        self.done = []
        self.r, self.w = os.pipe()
        os.set_blocking(self.r, False)
        self.buf = b""

    def opened(self):
        """The simulator holds the write end: close ours, so that its death ends the pipe."""
        os.close(self.w)

    def expected(self, c):
        """Whether *c* ended by the schedule (killed)."""
        return c in self.killed

    def poll(self):
        """Carry out what the simulator asked for; returns the processes started."""
        try:
            self.buf += os.read(self.r, 4096)
        except (BlockingIOError, OSError):
            pass
        started = []
        while b"\n" in self.buf:
            line, self.buf = self.buf.split(b"\n", 1)
            kind, a, t_ns = line.decode().split()
            a, t = int(a), int(t_ns) / 1e9
            c = self.running.get(a)
            if kind == "kill":
                if c is not None and c.alive():
                    c.signal(signal.SIGKILL)
                    self.killed.add(c)
                    self.say(f"fault schedule: killed {c.name} (pid {c.pid}) at t = {t:.3f} s")
                self.done.append({"kind": kind, "agent": a, "t": t, "pid": c.pid if c else None})
                continue
            self.starts[a] = self.starts.get(a, 0) + 1
            spec = self.specs[a]
            cmd = command(spec, self.python, self.pfile) + ["-p", f"incarnation:={self.starts[a]}"]
            name = f"{spec.name}_{self.starts[a]}_start"
            c = Child(name, cmd, self.run_dir / "logs" / f"{name}.log", self.env)
            self.running[a] = c
            started.append(c)
            self.say(f"fault schedule: started {name} (pid {c.pid}) at t = {t:.3f} s")
            self.done.append({"kind": kind, "agent": a, "t": t, "pid": c.pid, "log": f"logs/{name}.log"})
        return started

    def close(self):
        os.close(self.r)


def stop_all(children, grace, say):
    """SIGINT, then SIGTERM, then SIGKILL to every child's process group, each after *grace* s
    (blf_sim.processes.stop_groups); returns the names of children left running."""
    names = {c.proc: c.name for c in children}
    stop_groups([c.proc for c in children], grace, say, name=names.get)
    for c in children:
        try:
            c.proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            pass
    left = [c.name for c in children if c.alive() or group_alive(c.pid)]
    if left:
        say(f"warning: processes left running: {left}")
    return left


def parse_args(argv):
    ap = ArgumentParser(
        prog="blf-launch",
        description="Run the distributed swarm as ROS 2 processes: "
        "one simulator node and one agent node per quadcopter.",
    )
    ap.add_argument(
        "scenario",
        help="scenario: a YAML file, or the name of one installed with blf_sim "
        "(s1_distributed: share/blf_sim/config/s1_distributed.yaml)",
    )
    ap.add_argument(
        "topology",
        nargs="?",
        help="topology in ROS 2 params YAML format, or an installed name "
        "(path3, ring4, complete3); replaces the scenario's",
    )
    ap.add_argument("--out", help="run directory (default runs/<scenario>-<time>)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario entry")
    ap.add_argument("--step-timeout", type=float, default=10.0, help="s a node waits for a message (default 10)")
    ap.add_argument(
        "--startup-timeout", type=float, default=60.0, help="s to wait for every node to connect (default 60)"
    )
    ap.add_argument("--grace", type=float, default=3.0, help="s between SIGINT, SIGTERM and SIGKILL (default 3)")
    ap.add_argument(
        "--domain-id",
        default=None,
        help="ROS_DOMAIN_ID for the swarm: a number 0..232, or 'auto' "
        "(the default) to reserve a free one, so that two runs never share a domain by accident",
    )
    ap.add_argument("--force", action="store_true", help="start even if a barrier is violated at t = 0")
    ap.add_argument(
        "--use-sim-time",
        action="store_true",
        help="run every node with use_sim_time:=true (their clocks follow /clock; the results are the same)",
    )
    ap.add_argument(
        "--mission",
        metavar="FILE",
        help="lockstep: fly the commands of a mission file (blf_core/scenario/mission.py), each admitted "
        "by a prediction; the same record as blf-run --mission, bit for bit",
    )
    ap.add_argument(
        "--no-commands",
        action="store_true",
        help="do not offer /swarm/command (the simulator then keeps no twin of the controllers)",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument("--no-report", action="store_true", help="skip figures and report.md at the end")
    ap.add_argument("--no-mcap", action="store_true", help="do not record every topic into RUN_DIR/run.mcap")
    ap.add_argument(
        "--agents-per-process",
        default="auto",
        metavar="K",
        help="host K agent nodes per process (still one node per agent); auto (default): one per agent in the "
        "lockstep, and in real time as many per process as the machine's cores need (blf_sim.plan.auto_grouping; "
        "the launcher says what it chose)",
    )
    from blf_core.tools.cli import timing_args, timing_sets

    timing_args(
        ap,
        "realtime",
        "lockstep (default): every step waits for every message, bit for bit the offline "
        "run; realtime: the plant on its own timer, every agent on its own clock (the scenario's timing: "
        "section, e.g. --set timing.rtf=2 --set timing.qos=best_effort; blf_core/scenario/timing.py lists the keys)",
    )
    args = ap.parse_args(argv)
    args.set += timing_sets(args)
    return args


def check_options(args):
    """Validate the launcher's own options before anything is loaded or started; returns
    the requested ROS_DOMAIN_ID, or None for a free one (``auto``, the default)."""
    for name, (lo, hi) in LAUNCH_TIMEOUTS.items():
        v = getattr(args, name)
        if not lo <= v <= hi:  # the nodes' parameter ranges (NaN fails too)
            raise ConfigError(f"--{name.replace('_', '-')}: must be {lo:g}..{hi:g} s, got {v}")
    if getattr(args, "agents_per_process", "auto") != "auto":
        raw = str(args.agents_per_process)
        try:
            args.agents_per_process = int(raw)
        except ValueError:
            args.agents_per_process = 0
        if args.agents_per_process < 1:
            raise ConfigError(f"--agents-per-process: must be auto or an integer >= 1, got {raw[:40]!r}")
    if args.domain_id in (None, "auto"):
        return None
    try:
        d = int(args.domain_id)
    except ValueError:
        raise ConfigError(
            f"--domain-id: expected a number 0..{MAX_DOMAIN_ID} or 'auto', got {args.domain_id[:40]!r}"
        ) from None
    if not 0 <= d <= MAX_DOMAIN_ID:
        raise ConfigError(f"--domain-id: must be in 0..{MAX_DOMAIN_ID}, got {d}")
    return d


DISCOVERY_RANGES = ("SUBNET", "LOCALHOST", "OFF", "SYSTEM_DEFAULT")
CHOICES = {
    "BLF_EXECUTOR": ("lean", "single", "events"),
    "BLF_JIT": ("0", "1"),
    "BLF_PARAM_SERVICES": ("0", "1"),
    "BLF_PROFILE_CLOCK": ("wall", "cpu", "thread"),
    "ROS_AUTOMATIC_DISCOVERY_RANGE": DISCOVERY_RANGES,
}


def check_environment(env):
    """Validate the environment variables the nodes read, before anything starts (a bad
    value would otherwise surface in every node's log, or not at all)."""
    from blf_core.errors import short_repr

    for name, allowed in CHOICES.items():
        v = env.get(name)
        if v is not None and v not in allowed:
            raise ConfigError(f"environment {name}: must be one of {', '.join(allowed)}, got {short_repr(v)}")
    if env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "OFF" and not env.get("ROS_STATIC_PEERS"):
        raise ConfigError(
            "environment ROS_AUTOMATIC_DISCOVERY_RANGE: OFF without ROS_STATIC_PEERS: the nodes could "
            "not find each other"
        )
    rmw = env.get("RMW_IMPLEMENTATION")
    if rmw:
        from ament_index_python import get_resources

        known = sorted(set(get_resources("rmw_typesupport")) - {"rmw_implementation"})
        if rmw not in known:
            raise ConfigError(
                f"environment RMW_IMPLEMENTATION: {short_repr(rmw)} is not installed here "
                f"(installed: {', '.join(known) or 'none'})"
            )
    prof = env.get("BLF_PROFILE_DIR")
    if prof:
        try:
            pathlib.Path(prof).mkdir(parents=True, exist_ok=True)
            probe = pathlib.Path(prof) / f".blf-probe-{os.getpid()}"
            probe.write_bytes(b"0")
            probe.unlink()
        except OSError as exc:
            raise ConfigError(
                f"environment BLF_PROFILE_DIR: {short_repr(prof)}: cannot write there: {exc.strerror or exc}"
            ) from None


def mcap_check(published, path):
    """metrics.json's ``mcap`` entry: expected / recorded / lost per topic (bag_node.check_counts),
    or the reason the file cannot be read."""
    from .bag_node import check_counts

    try:
        return check_counts(published, path)
    except Exception as exc:  # noqa: BLE001 (any reader error: the file is damaged, the run is not)
        return {"file": str(path), "error": f"cannot read: {exc}"}


def mcap_lines(check, path, bag):
    """The summary's lines about the MCAP file: where it is, its counts, every loss as a warning."""
    if bag.proc.returncode != 0:
        yield f"  mcap: {path} is incomplete: the recorder {bag.describe_exit()} (logs/blf_bag.log)"
    if not check:
        if bag.proc.returncode == 0:
            yield f"  mcap: {path} (Foxglove, PlotJuggler, ros2 bag)"
        return
    if "error" in check:
        yield f"  warning: mcap: {path}: {check['error']}"
        return
    topics = check["topics"]
    expected = sum(t["expected"] for t in topics.values())
    used = sum(1 for t in topics.values() if t["expected"])  # fault topics usually carry none
    if not check["lost"]:
        yield (
            f"  mcap: {path}: every published message recorded ({check['recorded']} messages, "
            f"{used} topics; Foxglove, PlotJuggler, ros2 bag)"
        )
        return
    yield f"  mcap: {path}: {expected - check['lost']} of {expected} published messages recorded"
    for topic, t in topics.items():
        if t["lost"]:
            yield f"  warning: mcap lost {t['lost']} of {t['expected']} messages on {topic}"


def launcher_env(domain):
    """The nodes' environment: this process's, with DDS discovery on this machine unless set,
    unbuffered output, this launcher's pid (every node ends itself if it dies) and the
    ROS_DOMAIN_ID *domain*, or (None) a free one reserved for the run.

    Returns (env, the reservation to release at the end, or None).
    """
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env[LAUNCHER_PID] = str(os.getpid())  # every node ends itself if this process dies
    domain_ctx = None
    if domain is None:
        # a free domain of this machine, held for the run (another launcher, or a test
        # session, reserving through domain_coordinator gets a different one)
        import domain_coordinator

        domain_ctx = domain_coordinator.domain_id()
        env["ROS_DOMAIN_ID"] = str(domain_ctx.__enter__())
    else:
        env["ROS_DOMAIN_ID"] = str(domain)
    return env, domain_ctx


def start_swarm(args, scn, run_dir, py, pfile, env, faults, children):
    """Start the processes of the run's plan (blf_sim.plan.swarm_plan), appending each to
    *children* as it starts; an agent the fault schedule *faults* starts later is only handed
    to it, and the simulator gets the schedule's pipe.

    Returns (bag, sim, agents): the recorder's Child (None without MCAP), the simulator's and
    the agent processes'.
    """
    bag, sim, agents = None, None, []
    for spec in swarm_plan(
        scn,
        run_dir,
        mcap=not args.no_mcap,
        startup_timeout=args.startup_timeout,
        force=args.force,
        agents_per_process=args.agents_per_process,
        mission=args.mission,
        commands=not args.no_commands,
    ):
        if faults is not None and spec.module == "blf_agent.agent_node":
            faults.specs[spec.parameters["agent_id"]] = spec
            if spec.parameters["agent_id"] not in faults.initial:
                continue  # started later by the schedule
        fds = (faults.w,) if faults is not None and spec.module == "blf_sim.sim_node" else ()
        c = Child(
            spec.name,
            command(spec, py, pfile),
            run_dir / "logs" / f"{spec.name}.log",
            dict(env, BLF_FAULT_FD=str(faults.w)) if fds else env,
            pass_fds=fds,
        )
        children.append(c)
        if spec.module == "blf_sim.bag_node":
            bag = c
        elif spec.module == "blf_sim.sim_node":
            sim = c
        else:
            agents.append(c)
            if faults is not None:
                faults.running[spec.parameters["agent_id"]] = c
    if faults is not None:
        faults.opened()
    return bag, sim, agents


def supervise(sim, bag, agents, children, faults, stopping, grace, say):
    """Watch the swarm until the simulator ends, a node fails or a signal arrives
    (``stopping["sig"]``): the simulator's progress lines every 2 s at most, the fault
    schedule's starts (appended to *children* and *agents*).

    Returns (reason, failed): why the swarm is stopped (None: the simulator exited) and whether
    the run failed.
    """
    reason, failed = None, False
    last_print, last_line = 0.0, ""
    dead = []
    while True:
        time.sleep(0.1)
        if stopping["sig"] is not None:
            reason = f"{signal.Signals(stopping['sig']).name} received: stopping the swarm"
            failed = True
            break
        if sim.poll() is not None:
            if sim.proc.returncode < 0:
                reason = f"{sim.name} (pid {sim.pid}) {sim.describe_exit()}: stopping the swarm"
                failed = True
            break
        if faults is not None:
            for c in faults.poll():
                children.append(c)
                agents.append(c)
        dead = [
            c
            for c in agents + ([bag] if bag else [])
            if c.poll() is not None
            and c.proc.returncode != 0
            and not (c.join_refused() or (faults is not None and faults.expected(c)))
        ]
        if dead:
            c = dead[0]
            reason = f"{c.name} (pid {c.pid}) {c.describe_exit()}: stopping the swarm"
            failed = True
            say(reason)
            # an agent that failed on its own told the simulator why: give it a moment to record
            # that (one killed by a signal told nobody)
            end = time.monotonic() + (min(grace, 2.0) if c.proc.returncode > 0 else 0.0)
            while time.monotonic() < end and sim.poll() is None:
                time.sleep(0.05)
            break
        line = next((ln for ln in reversed(sim.tail(3)) if ln.startswith("progress:")), "")
        now = time.monotonic()
        if line and line != last_line and now - last_print > 2.0:
            say(line)
            last_print, last_line = now, line
    if reason and not dead:
        say(reason)
    return reason, failed


def wait_for_agents(sim, bag, children, grace):
    """After a completed run the agents finish on their own (status topic): wait *grace* s at
    most for every child but the simulator (2 s more with the recorder *bag*)."""
    end = time.monotonic() + grace
    while time.monotonic() < end + (2.0 if bag else 0.0) and any(c.poll() is None for c in children if c is not sim):
        time.sleep(0.05)


def report_exits(children, say):
    """Say how every child that failed ended, with the last lines of its log."""
    for c in children:
        if c.proc.returncode not in (0, None):
            tail = [ln for ln in c.tail(4) if ln.strip()]
            say(f"{c.name}: {c.describe_exit()}" + ("; last log lines:\n    " + "\n    ".join(tail) if tail else ""))


def complete_record(run_dir, mfile, sim, bag, faults, reason):
    """The run's metrics (*mfile*), completed with what the launcher knows: rebuilt from the
    rows on disk if the simulator died mid-run, the fault schedule carried out, the launcher's
    stop reason, the MCAP file's counts; written back when any of these was added.

    Returns the metrics; BlfError, OSError or ValueError when the record cannot be completed.
    """
    m = json.loads(mfile.read_text())
    if m.get("in_progress"):
        # the simulator died without ending its record: its rows are on disk, the metrics are rebuilt
        m, _ = rebuild_metrics(
            run_dir,
            f"{sim.name} (pid {sim.pid}) {sim.describe_exit()} before the run "
            "ended; the rows up to its last flush are kept",
        )
    if faults is not None:
        m.setdefault("launcher", {})["faults"] = faults.done
    if reason:
        m.setdefault("launcher", {})["stop_reason"] = reason
        if str(m.get("stop_reason")).startswith("interrupted"):
            # the simulator only saw the launcher's signal: what failed is the launcher's finding
            m["stop_reason"] = f"{reason.replace(': stopping the swarm', '')}; simulator: {m['stop_reason']}"
    mcap_file = run_dir / "run.mcap"
    if bag is not None and mcap_file.exists() and m.get("published"):
        m["mcap"] = mcap_check(m["published"], mcap_file)
    if reason or "mcap" in m or faults is not None:
        write_metrics(run_dir, m)
    return m


def print_summary(args, scn, m, run_dir, bag, agents):
    """The report (unless ``--no-report``, or the record could not be written in full), then the
    summary: the run, the MCAP file, the lockstep's rate."""
    if m.get("record_error"):
        args.no_report = True  # no space for figures either; the record is what counts
    from blf_core.tools.cli import summary_text, report_or_warn

    if not args.no_report:
        report_or_warn(run_dir)
    if m.get("mission"):  # each decision, as the simulator printed it (commands.jsonl has them all)
        log = run_dir / "logs" / "blf_sim.log"
        text = log.read_text(errors="replace") if log.exists() else ""
        for line in (ln for ln in text.splitlines() if ln.startswith("mission: ")):
            print(line)
    print(summary_text(m, run_dir))
    if bag is not None and (run_dir / "run.mcap").exists():
        for line in mcap_lines(m.get("mcap"), run_dir / "run.mcap", bag):
            print(line)
    if m.get("steps_per_s") and scn.timing.mode == "lockstep":
        print(
            f"  lockstep: {m['steps_per_s']:.0f} steps/s over {m['wall_time_s']:.1f} s "
            f"({scn.n} agent nodes in {len(agents)} process(es) + simulator)"
        )


def check_faults(scn, agents_per_process, sets=()):
    """ConfigError unless the launcher can carry out *scn*'s kills and starts (one agent per
    process) and every ``--set`` timing key of *sets* acts (the ROS lockstep, like the offline one,
    reads only ``timing.mode``: scenario.timing.refuse_ignored)."""
    from blf_core.scenario.timing import refuse_ignored

    refuse_ignored(sets, scn.timing)
    if agents_per_process != 1 and any(e[0] != "graph" for e in scn.timing.faults):
        raise ConfigError(
            f"--kill / --start (timing.faults) need one agent per process (--agents-per-process {agents_per_process})"
        )


def check_run(scn, args):
    """The launcher's checks of the scenario before anything is written: the grouping of the agents
    (``auto`` chosen here: blf_sim.plan.auto_grouping), the fault schedule (check_faults), and a
    --mission file, read and checked whole (lockstep only)."""
    if args.agents_per_process == "auto":
        args.agents_per_process, args.grouping = auto_grouping(scn, usable_cores())
    else:
        args.grouping = f"{args.agents_per_process} per process (--agents-per-process)"
    check_faults(scn, args.agents_per_process, args.set)
    if args.mission is None:
        return
    from blf_core.scenario.mission import load_mission

    if scn.timing.mode != "lockstep":
        raise ConfigError(f"--mission: a mission flies in the lockstep (timing.mode lockstep), not {scn.timing.mode!r}")
    load_mission(args.mission, scn)
    args.mission = str(pathlib.Path(args.mission).resolve())


def main(argv=None):
    args = parse_args(argv)
    say = (lambda s: None) if args.quiet else (lambda s: print(f"[blf-launch] {s}", flush=True))
    try:
        domain = check_options(args)
        check_environment(os.environ)
        run = prepare_run(
            args.scenario,
            args.topology,
            args.set,
            args.out,
            args.step_timeout,
            args.force,
            args.use_sim_time,
            check=lambda scn: check_run(scn, args),
        )
    except BlfError as exc:
        print(f"blf-launch: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    scn, run_dir, pfile, run_id = run.scenario, run.run_dir, run.params_file, run.run_id
    processes = [e for e in scn.timing.faults if e[0] != "graph"]  # what the launcher carries out

    env, domain_ctx = launcher_env(domain)
    py = sys.executable
    children = []
    stopping = {"sig": None}

    def on_signal(sig, _frame):
        stopping["sig"] = sig

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    say(
        f"{scn.name}: {scn.n} agents {list(scn.graph.agent_ids)}, {scn.steps} steps of {scn.dt} s "
        f"(t = {scn.horizon} s); run id {run_id}, ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={env['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
    )
    say(f"run directory {run_dir} (logs in logs/); agents: {args.grouping}")
    faults = FaultSchedule(scn, run_dir, py, pfile, env, say) if processes else None
    try:
        bag, sim, agents = start_swarm(args, scn, run_dir, py, pfile, env, faults, children)
        reason, failed = supervise(sim, bag, agents, children, faults, stopping, args.grace, say)
        if sim.poll() == 0 and not failed:
            # the run completed: the agents finish on their own (status topic); wait for them briefly
            # (after a failure, SIGINT stops them at once: one of them may be frozen)
            wait_for_agents(sim, bag, children, args.grace)
    finally:
        left = stop_all(children, args.grace, say)
        if faults is not None:
            faults.close()
        for s, h in old.items():
            signal.signal(s, h)
        if domain_ctx is not None:
            domain_ctx.__exit__(None, None, None)

    report_exits(children, say)
    mfile = run_dir / "metrics.json"
    if not mfile.exists():
        print(
            f"blf-launch: no run record was written (simulator {sim.describe_exit()}); logs in {run_dir}/logs",
            file=sys.stderr,
        )
        return EXIT_FAILED
    try:
        m = complete_record(run_dir, mfile, sim, bag, faults, reason)
    except (BlfError, OSError, ValueError) as exc:
        print(f"blf-launch: error: the run record in {run_dir} cannot be completed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    print_summary(args, scn, m, run_dir, bag, agents)
    ok = m.get("completed") and sim.proc.returncode == 0 and not failed and not left
    if ok:
        return EXIT_OK
    return (
        EXIT_LOST
        if sim.proc.returncode == EXIT_LOST and str(m.get("stop_reason")).startswith(SWARM_LOST)
        else EXIT_FAILED
    )


if __name__ == "__main__":
    sys.exit(main())
