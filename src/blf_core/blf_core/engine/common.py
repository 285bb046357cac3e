"""What every offline engine shares: the t = 0 refusal (:func:`preflight`), how a run's loop
ended (:class:`Outcome`), and the progress bar."""

import sys
import time

from blf_core.control import checker
from blf_core.errors import BlfError, RunStopped
from blf_core.record.store import prepare_dir


class InfeasibleStart(BlfError):
    """The scenario starts outside a barrier (checker verdict) and was not forced."""


def preflight(scn, out_dir, force, log, blf=True):
    """Before a run: the t = 0 barrier check (refused unless *force*; only recorded when not
    *blf*), then the output directory. Returns the checker's conditions."""
    conds = checker.check(scn)
    fail = checker.first_failure(conds) if blf else None
    if fail and not force:
        raise InfeasibleStart(f"refusing to run: {fail} (blf-check shows every barrier; --force runs anyway)")
    if fail:
        log(f"warning: {fail}; running anyway (--force)")
    prepare_dir(out_dir)
    return conds


class Outcome:
    """How an offline run's loop ended, as a context manager around it: ``completed`` if it left
    normally; a RunStopped or an interrupt (Ctrl-C, SIGTERM) is caught, logged and kept as
    ``reason``. Closes the progress bar *bar*, and times the loop (``wall``, s)."""

    def __init__(self, rec, log, bar=None):
        self.rec, self.log, self.bar = rec, log, bar
        self.completed, self.reason, self.wall = False, None, 0.0

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, typ, exc, _tb):
        self.wall = time.perf_counter() - self.t0
        if self.bar is not None:
            self.bar.close()
        if typ is None:
            self.completed = True
        elif issubclass(typ, RunStopped):
            self.reason = str(exc)
            self.log(f"run stopped: {self.reason}")
        elif issubclass(typ, KeyboardInterrupt):
            self.reason = f"interrupted (Ctrl-C or SIGTERM) at step {self.rec.rows}"
            self.log(self.reason)
        else:
            return False
        return True

    def write(self, out_dir, extra):
        """The record's end (Recorder.write); a record error other than the stop reason is logged."""
        m = self.rec.write(out_dir, self.completed, self.reason, extra)
        if m.get("record_error") and m["record_error"] != self.reason:
            self.log(f"run stopped: {m['record_error']}")  # the last rows did not fit
        return m


def progress_bar(show, total, desc):
    """A tqdm bar on stderr when *show* (None: for runs of 5000 steps or more), else None."""
    if not (show if show is not None else total >= 5000):
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", desc=desc, file=sys.stderr, mininterval=0.5, dynamic_ncols=True)
