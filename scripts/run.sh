#!/usr/bin/env bash
# The main job: the paper's scenario 1 (helix, line formation) with the
# distributed controller, as separate ROS 2 processes (one simulator node, one
# agent node per quadcopter), over t = 0..60 s so that the run, its MCAP
# recording and its figures take about a minute on a 2-core machine (--set
# horizon=100 for the span of the paper's Fig. 11). Sets everything up first.
# The gains: by default those blf-tune found (config/s1_distributed_tuned.yaml:
# settled in under 5 s); --gains paper runs the paper's, made feasible
# (config/s1_distributed.yaml: not settled within 60 s).
#   scripts/run.sh                      # default scenario, tuned gains
#   scripts/run.sh --gains paper        # the paper-feasible gains
#   scripts/run.sh --set horizon=20     # extra blf-launch options
# The run record goes to runs/<scenario>-<time>/ (printed at the end).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCENARIO=config/s1_distributed_tuned.yaml
ARGS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --gains)
      [[ $# -ge 2 ]] || { echo "run.sh: error: --gains needs a value: tuned or paper" >&2; exit 2; }
      case "$2" in
        tuned) SCENARIO=config/s1_distributed_tuned.yaml ;;
        paper) SCENARIO=config/s1_distributed.yaml ;;
        *) echo "run.sh: error: --gains: expected tuned or paper, got '$2'" >&2; exit 2 ;;
      esac
      shift 2 ;;
    *) ARGS+=("$1"); shift ;;
  esac
done
"$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
exec scripts/launch_swarm.sh "$SCENARIO" --domain-id auto --set horizon=60 "${ARGS[@]+"${ARGS[@]}"}"
