"""The offline engines: a whole swarm in one process (``blf-run``), lockstep or asynchronous.

lockstep      every agent's control of step k before the plant takes step k (the paper's timing)
asynchronous  agents on their own clocks, links with delay and loss: an event loop over named
              events in simulated time (:mod:`blf_core.protocol.asynchronous` is its protocol)
plant         AsyncPlant, the asynchronous plant side: this engine's and the ROS simulator node's
logs          the asynchronous plant side's tick log and membership log
common        the t = 0 refusal, how a run ended, the progress bar
mission       a mission in the lockstep: each command admitted by a twin flight, then applied

May import every layer below it (protocol, record, control, scenario, model, kernels); never
tools or studies. :func:`run` is the one entry: the scenario's ``timing.mode`` picks the engine.
"""

from blf_core.errors import BlfError


def run(scn, out_dir, progress=None, force=False, log=None, mission=None):
    """Run a scenario offline and write its record into *out_dir*; returns metrics.

    The scenario's ``timing.mode`` picks the engine: ``lockstep``
    (:func:`blf_core.engine.lockstep.run`) or ``async``
    (:func:`blf_core.engine.asynchronous.run`); ``realtime`` is the ROS swarm's.

    Parameters
    ----------
    scn : blf_core.scenario.config.Scenario
    out_dir : path
    progress : bool or None
        Show a progress bar on stderr (None: only for runs of 5000 steps or more).
    force : bool
        Run even if the t = 0 barrier check fails (the run then stops at the first
        barrier crossing, with the record kept).
    log : callable, optional
        Receives the run's warnings and stop reason as lines (default: stderr).
    mission : list of scenario.mission.Command, optional
        A mission to fly (engine.mission; the lockstep only).
    """
    if mission and scn.timing.mode != "lockstep":
        raise BlfError(
            f"--mission: a mission flies in the lockstep (timing.mode lockstep), not {scn.timing.mode!r}: "
            "the asynchronous engine does not take commands"
        )
    if scn.timing.mode == "async":
        from blf_core.engine import asynchronous

        return asynchronous.run(scn, out_dir, progress=progress, force=force, log=log)
    if scn.timing.mode == "realtime":
        raise BlfError(
            "timing.mode: 'realtime' is the ROS swarm's mode (blf-launch --timing realtime); offline, "
            "the same protocol runs as 'async' (blf-run --timing async)"
        )
    from blf_core.engine import lockstep

    return lockstep.run(scn, out_dir, progress=progress, force=force, log=log, mission=mission)
