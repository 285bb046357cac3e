#!/usr/bin/env bash
# Run the blf-swarm test suite. Sets everything up first (scripts/bootstrap.sh),
# reserves a ROS domain per session and keeps discovery on localhost.
#   scripts/test.sh                            # the whole suite
#   scripts/test.sh --fast                     # the developer's loop: no ROS process, nothing slow
#   scripts/test.sh test/core/test_graph.py    # one file; any pytest arguments work
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/bootstrap.sh"
# shellcheck disable=SC1091
set +u; source "$ROOT/scripts/env.sh"; set -u
cd "$ROOT"
args=()
if [[ "${1:-}" == "--fast" ]]; then
  shift
  args=(-m "not slow and not ros" -q -n 2)   # on two pytest-xdist workers
fi
set +e
python -m pytest "${args[@]}" "$@"
rc=$?
set -e
if [[ $rc -eq 5 ]]; then
  echo "test.sh: error: pytest collected no tests" >&2
  exit 1
fi
exit $rc
