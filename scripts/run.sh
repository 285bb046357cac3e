#!/usr/bin/env bash
# The main job: the paper's scenario 1 (helix, line formation) with the
# distributed controller, as separate ROS 2 processes (one simulator node, one
# agent node per quadcopter), over t = 0..60 s so that the run, its MCAP
# recording and its figures take about a minute on a 2-core machine (--set
# horizon=100 for the span of the paper's Fig. 11). Sets everything up first.
# The law and gains: by default the robust form with gains blf-tune found against
# 10 % loss, 12 ms delay and 2 ms jitter (config/s1_distributed_robust.yaml: settled
# in 4.3 s, 0.16 mm at 60 s, so at least as good as the tuned paper form's 4.7 s and
# 2 mm, and it holds that fault set); --gains tuned
# runs the paper's form with the gains tuned in the lockstep
# (config/s1_distributed_tuned.yaml), --gains paper the paper's gains, made feasible
# (config/s1_distributed.yaml: not settled within 60 s).
#   scripts/run.sh                      # default scenario, robust form
#   scripts/run.sh --gains tuned        # the paper's form, tuned gains
#   scripts/run.sh --gains paper        # the paper-feasible gains
#   scripts/run.sh --set horizon=20     # extra blf-launch options
# The run record goes to runs/<scenario>-<time>/ (printed at the end), or to --out DIR.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCENARIO=config/s1_distributed_robust.yaml
ARGS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --gains)
      [[ $# -ge 2 ]] || { echo "run.sh: error: --gains needs a value: robust, tuned or paper" >&2; exit 2; }
      case "$2" in
        robust) SCENARIO=config/s1_distributed_robust.yaml ;;
        tuned) SCENARIO=config/s1_distributed_tuned.yaml ;;
        paper) SCENARIO=config/s1_distributed.yaml ;;
        *) echo "run.sh: error: --gains: expected robust, tuned or paper, got '$2'" >&2; exit 2 ;;
      esac
      shift 2 ;;
    *) ARGS+=("$1"); shift ;;
  esac
done
"$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
exec scripts/launch_swarm.sh "$SCENARIO" --domain-id auto --set horizon=60 "${ARGS[@]+"${ARGS[@]}"}"
