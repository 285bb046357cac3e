"""Launch a blf swarm on a ROS 2 install: ``ros2 launch blf_sim swarm.launch.py``.

    ros2 launch blf_sim swarm.launch.py scenario:=s1_distributed topology:=ring4 \\
        out:=runs/my-run set:="horizon=30 gains.k2=5.0" rviz:=true

Arguments: ``scenario`` (an installed name or a YAML file), ``topology`` (an
installed name such as ``path3``/``ring4``, a params YAML, or empty for the
scenario's), ``out`` (the run directory; default ``runs/<scenario>-<time>``),
``set`` (KEY=VALUE overrides separated by spaces, as ``blf-run --set``),
``step_timeout`` (s), ``mcap`` (record ``run.mcap``), ``force`` (start outside a
barrier), ``use_sim_time`` (every node's clock follows ``/clock``), ``rviz`` (start
RViz with the shipped ``swarm.rviz``, on sim time).

The nodes, their names, namespaces and parameters come from
``blf_sim.plan.swarm_plan``, the plan ``blf-launch`` runs too; the run directory
and its ``params.yaml`` from ``blf_sim.plan.prepare_run``. The run ends when the
simulator exits (completed or stopped); the record is ``out``'s, as with
blf-launch (figures: ``blf-report OUT``). What blf-launch adds and this file
does not: a reserved free ROS domain (here, the environment's ROS_DOMAIN_ID),
the escalation to SIGKILL of a node that ignores SIGTERM (launch's own
SIGINT/SIGTERM/SIGKILL sequence applies), the MCAP count check, the report.
"""

import sys

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "scenario": ("s1_distributed", "scenario: an installed name (share/blf_sim/config) or a YAML file"),
    "topology": ("", "topology: an installed name (path3, ring4, complete3), a params YAML, or empty"),
    "out": ("", "run directory (default runs/<scenario>-<time>)"),
    "set": ("", "KEY=VALUE overrides separated by spaces, as blf-run --set"),
    "step_timeout": ("10.0", "s a node waits for a message"),
    "mcap": ("true", "record every topic into OUT/run.mcap"),
    "force": ("false", "start even if a barrier is violated at t = 0"),
    "use_sim_time": ("false", "every blf node's clock follows /clock"),
    "rviz": ("false", "start RViz with config/swarm.rviz (use_sim_time)"),
}


def _flag(context, name):
    value = LaunchConfiguration(name).perform(context).strip().lower()
    if value not in ("true", "false"):
        raise RuntimeError(f"launch argument {name}: expected true or false, got {value!r}")
    return value == "true"


def _nodes(context):
    from blf_core.errors import BlfError
    from blf_sim.plan import prepare_run, swarm_plan

    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    try:
        step_timeout = float(get("step_timeout"))
    except ValueError:
        raise RuntimeError(f"launch argument step_timeout: expected seconds, got {get('step_timeout')!r}") from None
    force, mcap, sim_time = _flag(context, "force"), _flag(context, "mcap"), _flag(context, "use_sim_time")
    try:
        run = prepare_run(
            get("scenario"),
            get("topology") or None,
            get("set").split(),
            get("out") or None,
            step_timeout,
            force,
            sim_time,
        )
    except BlfError as exc:
        raise RuntimeError(str(exc)) from None
    print(f"[swarm.launch.py] {run.scenario.name}: run id {run.run_id}, record in {run.run_dir}", file=sys.stderr)
    actions = []
    for spec in swarm_plan(run.scenario, run.run_dir, mcap=mcap, force=force):
        node = Node(
            package=spec.package,
            executable=spec.executable,
            name=None if spec.arguments else spec.name,
            namespace=spec.namespace,
            arguments=spec.arguments,
            output="screen",
            parameters=[str(run.params_file), spec.parameters],
        )
        actions.append(node)
        if spec.module == "blf_sim.sim_node":
            # the simulator's exit ends the run (the agents and the recorder end on its status)
            actions.append(
                RegisterEventHandler(OnProcessExit(target_action=node, on_exit=[EmitEvent(event=Shutdown())]))
            )
    return actions


def generate_launch_description():
    from blf_ros.share import config_dir

    args = [
        DeclareLaunchArgument(name, default_value=default, description=text)
        for name, (default, text) in ARGUMENTS.items()
    ]
    rviz = Node(
        package="rviz2",
        executable="rviz2",
        arguments=["-d", str(config_dir() / "swarm.rviz")],
        parameters=[{"use_sim_time": True}],
        condition=IfCondition(LaunchConfiguration("rviz")),
    )
    return LaunchDescription(args + [OpaqueFunction(function=_nodes), rviz])
