"""What the studies share: their options, the ``--out`` rule, the journal of finished jobs,
progress, interrupts and one parallel backend (Dask).

``blf-tune``, ``blf-sweep`` and ``blf-robustness`` each turn their input into a list of jobs
(a trial worker, a sample, a grid point); this module runs them and keeps what finished:

- **Options** (:func:`add_options`): ``--out DIR``, ``--resume``, ``--force`` (where a tool
  has no ``--force`` of its own), ``--workers N``, ``--scheduler ADDRESS`` (where the tool
  takes one), ``--no-progress``.
- **The --out rule** (:func:`claim_out`): a new or empty DIR is used; a non-empty one is
  refused, before anything is computed or written, unless ``--resume`` (go on with what it
  holds: the journal of the same settings, or the tune study) or ``--force`` (the tool's
  earlier outputs there are removed first; other files are left alone).
- **The journal** (:class:`Journal`): ``DIR/journal.jsonl``, the study's settings on its first
  line and then one line per finished job, flushed as each finishes; a study stopped in
  any way (Ctrl-C, SIGTERM, SIGKILL, a lost machine) keeps every job that finished, and
  ``--resume`` runs only the others. JSON keeps every float exactly, so a resumed study
  writes what an uninterrupted one would.
- **Outputs** (:func:`write_text`, :func:`save_figure`): each file written whole or not at
  all (a temporary file renamed into place).
- **Running** (:func:`run_jobs`): one worker runs the jobs in this process; more, or a
  ``--scheduler``, run them on Dask (a local cluster of worker processes on 127.0.0.1, or
  the given scheduler); Ctrl-C and SIGTERM stop the study, what finished is written, and
  the tool exits 1 (:data:`EXIT_INTERRUPTED`).

Layer: studies (the top). Imports record and tools (``tools.cli.sigterm_as_interrupt``).
"""

import json
import os
import pathlib
import sys
import time

from blf_core import limits
from blf_core.errors import BlfError, short_repr
from blf_core.limits import MAX_JOBS, MAX_SEED, SCHEDULER_TIMEOUT, WORKER_MIB, WORKERS_PER_CPU  # noqa: F401 (MAX_*: the tools')
from blf_core.record.metrics import INTERRUPTED  # a run of a study ending so is no result

EXIT_OK, EXIT_INTERRUPTED, EXIT_USAGE = 0, 1, 2
"""The studies' exit codes: ran (failed runs are results); interrupted or a job failed; bad input."""
JOURNAL = "journal.jsonl"
POLL_S = 0.2
"""s: how often a Dask study looks at its jobs (and calls the caller's tick)."""


# ------------------------------------------------------------------ input
def parse_int(text, option, minimum, maximum=None):
    """Integer *text* of *option* in *minimum*..*maximum* (no upper bound when None); raises
    BlfError naming the value."""
    try:
        v = int(str(text).strip())
    except ValueError:
        raise BlfError(f"{option}: {short_repr(text)} is not an integer") from None
    if v < minimum:
        raise BlfError(f"{option}: {v} is less than {minimum}")
    if maximum is not None and v > maximum:
        raise BlfError(f"{option}: {short_repr(v)} is more than {maximum}")
    return v


def add_options(ap, *, workers_default, workers_help, resume_help, force=True, scheduler=True):
    """Add the options every study takes to argparse parser *ap*.

    *force*: add ``--force`` (False where the tool's own ``--force`` covers the --out rule
    too); *scheduler*: add ``--scheduler``.
    """
    ap.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output directory: new or empty; a non-empty one only with --resume or --force",
    )
    ap.add_argument("--resume", action="store_true", help=resume_help)
    if force:
        ap.add_argument(
            "--force",
            action="store_true",
            help="start afresh in a non-empty --out: this tool's earlier outputs there are removed first",
        )
    ap.add_argument("--workers", default=workers_default, metavar="N", help=workers_help)
    if scheduler:
        ap.add_argument(
            "--scheduler",
            metavar="ADDRESS",
            help="run on an existing Dask scheduler (e.g. tcp://10.0.0.5:8786; its workers need blf_core "
            "installed) instead of --workers processes here",
        )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def parse_scheduler(text):
    """(host, port) of a ``--scheduler`` address ``[tcp://]HOST:PORT``; BlfError naming the value."""
    addr = str(text).strip()
    scheme, sep, rest = addr.partition("://")
    if not sep:
        scheme, rest = "tcp", addr
    if scheme != "tcp":
        raise BlfError(f"--scheduler {text!r}: only tcp:// addresses are served (tcp://HOST:PORT)")
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise BlfError(f"--scheduler {text!r}: expected tcp://HOST:PORT with a port in 1..65535")
    return host, int(port)


def check_scheduler(text):
    """Refuse a ``--scheduler`` *text* that is not an address or where nothing listens within
    SCHEDULER_TIMEOUT s (a TCP connection only, before anything is written); its
    ``tcp://HOST:PORT``."""
    import socket

    host, port = parse_scheduler(text)
    try:
        socket.create_connection((host, port), timeout=SCHEDULER_TIMEOUT).close()
    except OSError as exc:
        why = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise BlfError(
            f"--scheduler {text!r}: cannot connect to {host}:{port} within {SCHEDULER_TIMEOUT:g} s: {why}"
        ) from None
    return f"tcp://{host}:{port}" if ":" not in host else f"tcp://[{host}]:{port}"


def workers_of(args, default_all=False):
    """``--workers`` as an int in 1..max_local_workers() (None with *default_all*: the number of
    CPUs); a ``--scheduler`` (where the tool takes one) is checked too (:func:`check_scheduler`),
    and with one ``--workers`` is what this host does not run."""
    scheduler = getattr(args, "scheduler", None)
    if scheduler is not None:
        args.scheduler = check_scheduler(scheduler)
    if args.workers is None and default_all:
        return limits.cpus()
    n = parse_int(args.workers, "--workers", 1)
    top = limits.max_local_workers()
    if scheduler is None and n > top:
        raise BlfError(
            f"--workers: {n} local worker processes; this machine serves at most {top} "
            f"({WORKERS_PER_CPU} per CPU of {limits.cpus()}, {WORKER_MIB} MiB each of the memory "
            "available): fewer, or --scheduler for a cluster"
        )
    return n


def claim_out(text, *, resume, force, outputs, holds):
    """Check ``--out`` *text* against the --out rule (module docstring) before anything runs
    (:func:`blf_core.record.store.claim_dir`).

    Parameters
    ----------
    text : str
        The ``--out`` argument.
    resume, force : bool
        ``--resume`` and ``--force``.
    outputs : iterable of str
        The names (files or directories) the tool writes in DIR: what ``--force`` removes.
    holds : str
        What ``--resume`` goes on with, for the messages (e.g. ``"runs"``).

    Returns
    -------
    (pathlib.Path, bool)
        DIR, created and proven writable, and whether it held something to resume (False with
        ``--force`` or when new or empty).

    Raises
    ------
    BlfError
        An empty path, a file, both options, a non-empty DIR without either of them, a DIR
        that cannot be written.
    """
    from blf_core.record.store import claim_dir

    hint = f"--resume goes on with the {holds} it holds, --force starts afresh"
    return claim_dir(text, resume=resume, force=force, outputs=outputs, hint=hint)


def check_out(text, *, resume, force, holds):
    """The refusals of :func:`claim_out` alone (nothing is made or removed): for a tool that has
    long work to do before it claims ``--out`` (blf-sweep draws its samples), so that a refused
    folder is refused at once."""
    from blf_core.record.store import claim_dir

    hint = f"--resume goes on with the {holds} it holds, --force starts afresh"
    claim_dir(text, resume=resume, force=force, outputs=(), hint=hint, create=False)


# ------------------------------------------------------------------ what finished
def _differences(held, mine):
    return [k for k in sorted(set(held) | set(mine)) if held.get(k) != mine.get(k)]


class Journal:
    """``DIR/journal.jsonl``: the settings of a study and the result of every job that finished.

    Parameters
    ----------
    out : pathlib.Path
        The study's directory.
    settings : dict
        What makes two studies the same study (JSON-serialisable); a resumed journal must
        hold the same, except for the keys in *growable*.
    resume : bool
        Read the journal there and go on with it (BlfError if there is none); else start a new one.
    growable : iterable of str
        Settings that may differ on resume (e.g. the number of samples asked for).

    Attributes
    ----------
    done : dict
        key (str) -> result (dict) of every finished job, the resumed ones included.
    resumed : int
        How many of them the journal held at the start.
    """

    def __init__(self, out, settings, resume, growable=()):
        self.path = pathlib.Path(out) / JOURNAL
        self.settings = json.loads(json.dumps(settings))
        self.done = {}
        if resume:
            if not self.path.exists():
                raise BlfError(
                    f"--resume: {self.path.parent} holds no {JOURNAL} (not a study of this tool to go on with; "
                    "--force starts afresh)"
                )
            self._read(set(growable))
        else:
            self.path.unlink(missing_ok=True)
            self._append({"settings": self.settings})
        self.resumed = len(self.done)

    def _read(self, growable):
        lines = self.path.read_text().splitlines()
        try:
            head = json.loads(lines[0])["settings"]
        except (IndexError, KeyError, TypeError, ValueError):
            raise BlfError(f"--resume: {self.path}: not a study's journal (no settings on its first line)") from None
        for ln in lines[1:]:
            try:
                rec = json.loads(ln)
                self.done[rec["key"]] = rec["result"]
            except (KeyError, TypeError, ValueError):
                continue  # a line cut by a kill (the last one): that job runs again
        diff = [k for k in _differences(head, self.settings) if k not in growable]
        if diff:
            raise BlfError(
                f"--resume: {self.path.parent} holds a study with other {', '.join(diff)}: "
                + ", ".join(f"{k} = {head.get(k)!r}" for k in diff)
                + " (give another --out, or --force to start afresh)"
            )
        # rewrite it whole: the new settings, and without a cut last line
        body = [json.dumps({"settings": self.settings})] + [
            json.dumps({"key": k, "result": r}) for k, r in self.done.items()
        ]
        write_text(self.path, "\n".join(body) + "\n")

    def _append(self, obj):
        with open(self.path, "a") as f:
            f.write(json.dumps(obj) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def add(self, key, result):
        """Keep *result* of the job *key*, on disk at once."""
        self.done[key] = result
        self._append({"key": key, "result": result})


# ------------------------------------------------------------------ output
def write_text(path, text):
    """Write *text* to *path* whole or not at all (a temporary file renamed into place)."""
    from blf_core.record.store import atomic_write

    atomic_write(pathlib.Path(path), text)


def save_figure(fig, path, dpi=110):
    """Save matplotlib *fig* to *path* whole or not at all, and close it."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
        import matplotlib.pyplot as plt

        plt.close(fig)


def progress(total, unit, desc, disable, initial=0, transient=False):
    """The studies' progress bar on stderr (tqdm). A *transient* bar (a stage before the work, which
    may still end in a refusal) shows only after 1 s and is erased when it closes, so that a
    refusal stays one line."""
    from tqdm import tqdm

    more = {"delay": 1.0, "leave": False} if transient else {}
    return tqdm(
        total=total, initial=initial, unit=unit, desc=desc, file=sys.stderr, disable=disable, dynamic_ncols=True, **more
    )


def fail(prog, exc):
    """Print the one line of a refused input; returns :data:`EXIT_USAGE`."""
    print(f"{prog}: error: {exc}", file=sys.stderr)
    return EXIT_USAGE


# ------------------------------------------------------------------ running
def stopped_by_interrupt(stop_reason):
    """Raise KeyboardInterrupt when *stop_reason* (metrics.json) is the engine's catch of a Ctrl-C
    or SIGTERM in this process: call it in ``on_result`` of :func:`run_jobs`."""
    if str(stop_reason or "").startswith(INTERRUPTED):
        raise KeyboardInterrupt


def _workers_ignore_sigint():
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Ran:
    """What :func:`run_jobs` did: ``interrupted`` (Ctrl-C, SIGTERM), ``errors`` ((job, exception)
    of each job that raised), ``wall_s``."""

    def __init__(self):
        self.interrupted, self.errors, self.wall_s = False, [], 0.0


def dask_client(scheduler, workers):
    """(Client, LocalCluster or None): a client of *scheduler*, else of a new local cluster of
    *workers* single-threaded processes listening on 127.0.0.1 only (free ports). BlfError when
    the scheduler cannot be reached."""
    import logging

    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=f"{2 * SCHEDULER_TIMEOUT:g}s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise BlfError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # its HTTP server: on this host, a free port
        silence_logs=logging.CRITICAL,  # a stopped study's workers log their lost scheduler with a traceback
    )
    client = Client(cluster)
    # a Ctrl-C at the terminal reaches the whole process group: only this process decides
    client.run(_workers_ignore_sigint)
    return client, cluster


def _close(*things):
    for c in things:
        if c is not None:
            try:
                c.close()
            except Exception:  # noqa: BLE001 (closing after an interrupt or a lost scheduler)
                pass


def _run_here(fn, jobs, on_result, ran):
    for job in jobs:
        try:
            r = fn(job)
        except (KeyboardInterrupt, BlfError):
            raise
        except Exception as exc:  # noqa: BLE001 (a job's error is reported, the others go on)
            ran.errors.append((job, exc))
            continue
        on_result(job, r)


def _run_on_dask(fn, jobs, workers, scheduler, on_result, tick, ran):
    client = cluster = None
    try:
        client, cluster = dask_client(scheduler, workers)
        pending = {client.submit(fn, job, pure=False): job for job in jobs}
        while pending:
            for fut in [f for f in pending if f.done()]:
                job = pending.pop(fut)
                try:
                    r = fut.result()
                except BlfError:
                    raise
                except Exception as exc:  # noqa: BLE001 (a task's error is reported, the others go on)
                    ran.errors.append((job, exc))
                    continue
                on_result(job, r)
            if tick is not None:
                tick()
            if pending:
                time.sleep(POLL_S)
    finally:
        _close(client, cluster)


def run_jobs(fn, jobs, *, workers, on_result, scheduler=None, tick=None, in_process=True):
    """Run ``fn(job)`` for every job of *jobs*; ``on_result(job, result)`` for each as it finishes.

    With one worker, no *scheduler* and *in_process*, in this process, in order; else on Dask
    (:func:`dask_client`), *fn* and the jobs pickled to the workers, *tick* called about every
    :data:`POLL_S` s while they run. Ctrl-C and SIGTERM (while this runs) stop the study: the
    jobs in flight are abandoned (a local cluster's processes are stopped). A job that raises
    BlfError stops the study with it (bad input the validation let through); any other
    exception is kept in :attr:`Ran.errors` and the other jobs go on. *on_result* may raise
    KeyboardInterrupt to stop the study as an interrupt.

    Returns
    -------
    Ran
    """
    from blf_core.tools.cli import sigterm_as_interrupt

    ran, t0 = Ran(), time.perf_counter()
    try:
        with sigterm_as_interrupt():
            if workers == 1 and scheduler is None and in_process:
                _run_here(fn, jobs, on_result, ran)
            else:
                _run_on_dask(fn, jobs, workers, scheduler, on_result, tick, ran)
    except KeyboardInterrupt:
        ran.interrupted = True
    ran.wall_s = time.perf_counter() - t0
    return ran
