"""The studies' harness (blf_core.studies.harness): the --out rule, the journal of finished jobs,
and running jobs here or on Dask with errors and interrupts kept apart from results."""

import json
import math

import pytest

from blf_core.errors import BlfError
from blf_core.studies import harness as hs

OUTPUTS = ("table.csv", "figures", hs.JOURNAL)


def _claim(path, resume=False, force=False):
    return hs.claim_out(str(path), resume=resume, force=force, outputs=OUTPUTS, holds="runs")


def test_a_new_or_empty_out_is_taken_and_created(tmp_path):
    out, resume = _claim(tmp_path / "a" / "b")
    assert out.is_dir() and resume is False and list(out.iterdir()) == []
    (tmp_path / "empty").mkdir()
    assert _claim(tmp_path / "empty", resume=True) == (tmp_path / "empty", False)  # nothing to resume


@pytest.mark.parametrize("flags", [{}, {"resume": True, "force": True}])
def test_a_non_empty_out_without_one_flag_is_refused_and_left_alone(tmp_path, flags):
    (tmp_path / "table.csv").write_text("old")
    with pytest.raises(BlfError) as e:
        _claim(tmp_path, **flags)
    assert str(tmp_path) in str(e.value) or "give one" in str(e.value)
    assert (tmp_path / "table.csv").read_text() == "old"


def test_force_removes_the_tools_outputs_and_nothing_else(tmp_path):
    (tmp_path / "table.csv").write_text("old")
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "a.png").write_bytes(b"png")
    (tmp_path / "mine.txt").write_text("keep")
    out, resume = _claim(tmp_path, force=True)
    assert resume is False and sorted(p.name for p in out.iterdir()) == ["mine.txt"]


def test_resume_says_there_is_something_to_resume(tmp_path):
    (tmp_path / "table.csv").write_text("old")
    assert _claim(tmp_path, resume=True) == (tmp_path, True)
    assert (tmp_path / "table.csv").read_text() == "old"


@pytest.mark.parametrize("bad, says", [("", "an empty path"), ("file", "exists and is not a directory")])
def test_an_out_that_cannot_be_a_directory_is_refused(tmp_path, bad, says):
    (tmp_path / "file").write_text("")
    with pytest.raises(BlfError, match=says):
        _claim(tmp_path / bad if bad else "")


def test_the_journal_keeps_results_exactly_and_resumes_them(tmp_path):
    settings = {"grid": [0.1, 0.2], "seeds": 1, "name": "s"}
    j = hs.Journal(tmp_path, settings, resume=False)
    rows = {"a": {"x": 0.1 + 0.2, "nan": math.nan, "ok": True, "n": 3}, "b": {"x": 1e-300, "s": "é"}}
    for k, r in rows.items():
        j.add(k, r)
    again = hs.Journal(tmp_path, dict(settings, seeds=2), resume=True, growable=("seeds",))
    assert again.resumed == 2 and list(again.done) == ["a", "b"]
    assert again.done["a"]["x"] == 0.1 + 0.2 and math.isnan(again.done["a"]["nan"]) and again.done["b"] == rows["b"]
    assert json.loads((tmp_path / hs.JOURNAL).read_text().splitlines()[0])["settings"]["seeds"] == 2


def test_a_journal_cut_by_a_kill_keeps_the_lines_before_the_cut(tmp_path):
    j = hs.Journal(tmp_path, {"s": 1}, resume=False)
    j.add("a", {"v": 1})
    j.add("b", {"v": 2})
    text = (tmp_path / hs.JOURNAL).read_text()
    (tmp_path / hs.JOURNAL).write_text(text[: len(text) - 5])  # the last line cut short
    again = hs.Journal(tmp_path, {"s": 1}, resume=True)
    assert again.done == {"a": {"v": 1}}
    again.add("b", {"v": 2})
    assert hs.Journal(tmp_path, {"s": 1}, resume=True).done == {"a": {"v": 1}, "b": {"v": 2}}


def test_resuming_another_study_or_no_journal_is_refused(tmp_path):
    hs.Journal(tmp_path, {"seed": 1, "delays": [0]}, resume=False)
    with pytest.raises(BlfError, match=r"other seed: seed = 1") as e:
        hs.Journal(tmp_path, {"seed": 2, "delays": [0]}, resume=True)
    assert "--force" in str(e.value)
    with pytest.raises(BlfError, match="holds no journal.jsonl"):
        hs.Journal(tmp_path / "elsewhere", {"seed": 1}, resume=True)
    (tmp_path / hs.JOURNAL).write_text("not json\n")
    with pytest.raises(BlfError, match="not a study's journal"):
        hs.Journal(tmp_path, {"seed": 1}, resume=True)


def square(job):
    if job == 3:
        raise ValueError("three")
    if job == 4:
        raise BlfError("job 4: bad input")
    return job * job


@pytest.mark.parametrize("workers, in_process", [(1, True), (2, True), (1, False)])
def test_jobs_run_here_or_on_dask_with_the_same_results_and_errors(workers, in_process):
    got = {}
    ran = hs.run_jobs(
        square, [0, 1, 2, 3, 5], workers=workers, in_process=in_process, on_result=lambda j, r: got.update({j: r})
    )
    assert got == {0: 0, 1: 1, 2: 4, 5: 25} and not ran.interrupted
    assert [(j, type(e).__name__, str(e)) for j, e in ran.errors] == [(3, "ValueError", "three")]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_jobs_blf_error_stops_the_study_with_it(workers):
    with pytest.raises(BlfError, match="job 4: bad input"):
        hs.run_jobs(square, [4, 0], workers=workers, on_result=lambda j, r: None)


def test_an_interrupt_from_a_result_stops_the_study_and_keeps_what_finished():
    got = []

    def on_result(job, r):
        if job == 2:
            raise KeyboardInterrupt
        got.append(job)

    ran = hs.run_jobs(square, [0, 1, 2, 5], workers=1, on_result=on_result)
    assert ran.interrupted and got == [0, 1]
    with pytest.raises(KeyboardInterrupt):
        hs.stopped_by_interrupt("interrupted (Ctrl-C or SIGTERM) at step 12")
    hs.stopped_by_interrupt("agent 2: barrier margin a_b5 = -0.1 <= 0 at step 3 (t = 0.03 s)")
    hs.stopped_by_interrupt(None)


class _Args:
    def __init__(self, workers, scheduler=None):
        self.workers, self.scheduler = workers, scheduler


def test_local_workers_are_bounded_by_the_machine_at_the_boundary(monkeypatch):
    """max_local_workers: 4 per CPU, no more than the memory holds at 200 MiB each; exactly the
    bound is taken, one more refused naming both; with a scheduler the bound is not this host's."""
    from blf_core import limits

    monkeypatch.setattr(limits, "cpus", lambda: 3)
    monkeypatch.setattr(limits, "available_mib", lambda: 10_000.0)
    assert limits.max_local_workers() == 12
    monkeypatch.setattr(limits, "available_mib", lambda: 1_000.0)
    assert limits.max_local_workers() == 5
    monkeypatch.setattr(limits, "available_mib", lambda: 50.0)
    assert limits.max_local_workers() == 1
    monkeypatch.setattr(limits, "available_mib", lambda: None)
    assert limits.max_local_workers() == 12
    assert hs.workers_of(_Args("12")) == 12
    with pytest.raises(BlfError, match=r"--workers: 13 local worker processes; this machine serves at most 12 "):
        hs.workers_of(_Args("13"))
    with pytest.raises(BlfError, match="--workers: 0 is less than 1"):
        hs.workers_of(_Args("0"))


@pytest.mark.parametrize(
    "text, host, port",
    [("tcp://10.0.0.5:8786", "10.0.0.5", 8786), ("localhost:1", "localhost", 1), ("tcp://[::1]:65535", "::1", 65535)],
)
def test_a_scheduler_address_is_parsed(text, host, port):
    assert hs.parse_scheduler(text) == (host, port)


@pytest.mark.parametrize(
    "text",
    ["10.0.0.5", "tcp://10.0.0.5", "tcp://:8786", "tcp://h:0", "tcp://h:65536", "tcp://h:87a", "tls://h:1", "", "h:-1"],
)
def test_a_scheduler_address_without_host_or_port_is_refused(text):
    with pytest.raises(BlfError, match="--scheduler"):
        hs.parse_scheduler(text)


def test_a_scheduler_that_does_not_listen_is_refused_within_its_timeout():
    import socket
    import time

    s = socket.socket()
    s.bind(("127.0.0.1", 0))  # bound, not listening: a connection is refused
    port = s.getsockname()[1]
    t0 = time.monotonic()
    try:
        with pytest.raises(BlfError, match=f"cannot connect to 127.0.0.1:{port} within 5 s"):
            hs.check_scheduler(f"tcp://127.0.0.1:{port}")
    finally:
        s.close()
    assert time.monotonic() - t0 < hs.SCHEDULER_TIMEOUT + 5
    with socket.socket() as ls:  # one that listens is taken, as the address Dask takes
        ls.bind(("127.0.0.1", 0))
        ls.listen()
        port = ls.getsockname()[1]
        assert hs.check_scheduler(f"127.0.0.1:{port}") == f"tcp://127.0.0.1:{port}"
