#!/usr/bin/env bash
# The main job: the paper's scenario 1 (helix, line formation) with the
# distributed controller, as separate ROS 2 processes (one simulator node, one
# agent node per quadcopter), with the shipped feasible values
# (config/s1_distributed.yaml), over t = 0..60 s so that the run, its MCAP
# recording and its figures take under a minute on a 2-core machine (--set
# horizon=100 for the span of the paper's Fig. 11). Sets everything up first.
#   scripts/run.sh                      # default scenario
#   scripts/run.sh --set horizon=20     # extra blf-launch options
# The run record goes to runs/<scenario>-<time>/ (printed at the end).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
exec scripts/launch_swarm.sh config/s1_distributed.yaml --domain-id auto --set horizon=60 "$@"
