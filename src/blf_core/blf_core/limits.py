"""Every bound blf-swarm sets on its input, in one place: what the code and the machine serve.

Each bound is checked before anything starts or is written, by the module named beside it
(which imports it from here), with a message naming the value and the range;
docs/TROUBLESHOOTING.md's table "Bounds" lists them all (test/core/test_limits.py holds the
two together). Machine-dependent bounds are functions of what the machine has (CPUs,
available memory), evaluated when the command runs.

Layer: the bottom (beside errors.py); imports nothing of blf_core.
"""

# ------------------------------------------------------------------ files and scenarios
MAX_YAML_BYTES = 1 << 20
"""Largest scenario or topology file read (bytes); a larger one is refused unread (scenario.config)."""
MAX_YAML_DEPTH = 32
"""Deepest nesting of mappings and lists accepted in a YAML file (scenario.config)."""
MAX_NAME = 100
"""Longest scenario name, characters (it names the run directory; scenario.config)."""
MAX_RECORD_BYTES = 2 << 30
"""Largest run record, bytes: its time series is allocated in memory for the whole horizon
(scenario.config)."""
MAX_AGENTS = 1000
"""Most agents a topology may have: the N x N matrices are allocated after this check (model.graph)."""
MAX_AGENT_ID = 2**31 - 1
"""Largest agent id: the messages' agent_id field and the nodes' agent_id parameter (model.graph)."""
MAGNITUDE_RANGE = (1e-100, 1e100)
"""The magnitudes a scenario's numbers may have, zero aside (gains, parameters, initial values,
the trajectory, topology weights): the laws square them and multiply them together, and beyond
these float64 overflows or underflows to 0 (scenario.config, model.trajectory, model.graph)."""
ROW_BLEND_RANGE = (1e-3, 10.0)
"""s: the row blend's time constants accepted (scenario.config)."""
FILTER_WN_MAX = 1000.0
"""rad/s: the largest command-filter frequency (a sub-step per 0.5 / wn s of a control; scenario.config)."""

# ------------------------------------------------------------------ missions
MISSION_DURATION_RANGE = (0.1, 3600.0)
"""s: a mission command's duration or blend (ten control periods at 100 Hz to an hour; scenario.mission)."""
MISSION_MAX_COMMANDS = 10_000
"""The most commands of a mission file, and waypoints or polynomial pieces of one command (scenario.mission)."""
MISSION_MAX_POSITION = 1e4
"""m: the largest |coordinate| of a goal, a waypoint, an offset or a height (scenario.mission)."""
MISSION_MAX_SPEED = 100.0
"""m/s: the largest speed limit a go_to takes (scenario.mission)."""
LANDING_SEPARATION = 0.3
"""m: the least horizontal distance of two agents' landing points (their offsets in x, y; scenario.mission)."""

# ------------------------------------------------------------------ timing
RTF_RANGE = (0.01, 100.0)
"""The real-time factors served: 100 times slower than real time to 100 times faster (scenario.timing)."""
MIN_PHYSICS_STEP = 1e-5
"""s: the shortest plant step, 100 000 steps per simulated second (scenario.timing)."""
MAX_TIME = 1e6
"""s: the longest of the timing section's durations (jitter, stale_after, control_timeout,
leave_after, switch_after; scenario.timing)."""
MAX_SKEW_PPM = 99999
"""ppm: the largest clock skew (a clock 10 % off is no clock; scenario.timing)."""
MAX_DELAY = 3600.0
"""s: the largest value of a delay specification (a row delayed beyond timing.leave_after is that
of a neighbour that left; model.links)."""
MAX_EVENTS = 5e7
"""Plant steps and control ticks an offline asynchronous run may take: at the tens of thousands
per second the engine does here, half an hour or more (scenario.timing.check_work)."""
MAX_WALL_RATE_PER_CPU = 5e4
"""Plant steps and control ticks per wall-clock second and CPU a real-time run may ask for
(scenario.timing.check_work)."""

# ------------------------------------------------------------------ studies
MAX_JOBS = 100_000
"""The most runs a study holds (trials, samples, grid points x seeds): each is a journal line and
a job in memory, and at seconds a run more would take days (studies.harness)."""
MAX_SEED = 2**63 - 1
"""The largest --seed (numpy's generators take 64-bit seeds; studies.harness)."""
MAX_ROBUST_SEEDS = 1000
"""The most runs blf-tune makes of one trial under --robust (studies.tune)."""
WORKERS_PER_CPU = 4
"""Local Dask worker processes per CPU at most: the runs are CPU-bound, more only wait (studies.harness)."""
WORKER_MIB = 200
"""MiB a local worker process takes (Python, numpy, numba, one run's arrays), for the memory
bound (studies.harness)."""
SCHEDULER_TIMEOUT = 5.0
"""s a --scheduler is given to answer a TCP connection before the study is refused (studies.harness)."""
STORAGE_TIMEOUT = 5.0
"""s an explicit --storage database server is given to answer before blf-tune refuses it (studies.tune)."""

# ------------------------------------------------------------------ ROS tools
BENCH_MAX_ROS_AGENTS = 64
"""The most agents of a blf-bench ROS run: one process each (blf_sim.bench)."""
BENCH_MAX_STEPS = 1_000_000
"""The most steps of a blf-bench run and round trips of its floor measurement (blf_sim.bench)."""
LAUNCH_TIMEOUTS = {"step_timeout": (0.01, 3600.0), "startup_timeout": (0.1, 3600.0), "grace": (0.01, 600.0)}
"""s: blf-launch's --step-timeout, --startup-timeout and --grace (the nodes' parameter ranges; blf_sim.launch)."""
MAX_DOMAIN_ID = 232
"""The largest ROS_DOMAIN_ID rmw accepts (blf_sim.launch)."""
TOPOLOGY_MAX_TIMEOUT = 3600.0
"""s: the longest blf-topology --timeout (rclpy's waits take finite numbers of ns; blf_sim.topology_tool)."""
TOPIC_MAX_COUNT = 10**9
"""The largest blf-topic --window and --count (a window is held in memory; blf_agent.topic_tool)."""
TOPIC_MAX_SECONDS = 1e6
"""s: the longest blf-topic --duration and --timeout (blf_agent.topic_tool)."""


def magnitude_problem(v):
    """What is wrong with the magnitude of the finite float *v* (None: nothing): |v| outside
    MAGNITUDE_RANGE, zero aside."""
    lo, hi = MAGNITUDE_RANGE
    if abs(v) > hi:
        return f"|{v!r}| is more than {hi:g}"
    if v != 0 and abs(v) < lo:
        return f"|{v!r}| is less than {lo:g} (and not 0)"
    return None


def cpus():
    """The CPUs this process may run on (its affinity, else os.cpu_count(); at least 1)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def available_mib():
    """MemAvailable of /proc/meminfo in MiB (None where there is none)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return None


def max_local_workers():
    """The most local worker processes this machine serves: WORKERS_PER_CPU per CPU, and no more
    than the available memory holds at WORKER_MIB each (at least 1)."""
    n = WORKERS_PER_CPU * cpus()
    mib = available_mib()
    return max(1, min(n, int(mib // WORKER_MIB))) if mib is not None else n
