"""blf-run stopped by SIGTERM keeps what it has computed, as Ctrl-C does."""

import json
import subprocess
import sys

CHILD = """
import os, signal, sys
# a child of a background job inherits SIGINT ignored (no KeyboardInterrupt): this test is about
# the answer to the signal, so the child takes Python's own handler first
signal.signal(signal.SIGINT, signal.default_int_handler)
from blf_core.engine import lockstep as engine
call = engine.Controllers.__call__

def stop_at_100(self, step, *args):
    if step == 100:
        os.kill(os.getpid(), signal.{sig})
    return call(self, step, *args)

engine.Controllers.__call__ = stop_at_100
from blf_core.tools.cli import run_main
sys.exit(run_main(["config/s1_centralized.yaml", "--out", sys.argv[1], "--no-report", "--no-progress"]))
"""


def _run_with(sig, out, root):
    return subprocess.run(
        [sys.executable, "-c", CHILD.replace("{sig}", sig), str(out)],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_sigterm_writes_the_partial_record_and_exits_1(tmp_path, root):
    for sig in ("SIGTERM", "SIGINT"):
        out = tmp_path / sig
        r = _run_with(sig, out, root)
        assert r.returncode == 1, r.stderr
        assert "Traceback" not in r.stderr
        m = json.loads((out / "metrics.json").read_text())
        assert m["completed"] is False and m["rows"] == 100
        assert m["stop_reason"] == "interrupted (Ctrl-C or SIGTERM) at step 100"
        rows = (out / "timeseries.csv").read_text().splitlines()
        assert len(rows) == 1 + 100
