#!/usr/bin/env bash
# Set up everything blf-swarm needs, idempotently:
#   1. check the system prerequisites (python3 >= 3.11 with venv and headers, cmake, g++, make);
#   2. create .venv and install the pinned packages (requirements/lock.txt: ROS 2 Jazzy
#      wheels, colcon, numpy, scipy, pytest, ...), or, where /opt/ros/jazzy exists,
#      use that ROS and add only requirements/tools.txt;
#   3. repair the wheels' exported CMake files that name a non-existent
#      /opt/python/cp311-cp311 include tree (only files inside .venv are touched);
#   4. colcon build the packages under src/ whose sources changed since the last build
#      (and, when blf_core was rebuilt, compile its numba kernels into their cache).
# A second run with nothing changed installs and builds nothing.
#
# Usage: scripts/bootstrap.sh [--quiet]
# Environment: BLF_PYTHON (python to create the venv with, default python3).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
QUIET=0
[[ "${1:-}" == "--quiet" ]] && QUIET=1

say() { [[ $QUIET -eq 1 ]] || echo "[bootstrap] $*"; }
die() { echo "bootstrap: error: $*" >&2; exit 1; }

PY="${BLF_PYTHON:-python3}"
ROS_SYSTEM=""
[[ -f /opt/ros/jazzy/setup.bash ]] && ROS_SYSTEM=/opt/ros/jazzy

# ---------------------------------------------------------------- 1. prerequisites
command -v "$PY" >/dev/null 2>&1 || die "'$PY' not found: install the Debian package 'python3' (apt-get install python3)"
"$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
  || die "Python >= 3.11 is required, '$PY' is $("$PY" -c 'import sys; print(sys.version.split()[0])')"
"$PY" -c 'import venv, ensurepip' >/dev/null 2>&1 \
  || die "the Python venv module is missing: install the Debian package 'python3-venv' (apt-get install python3-venv)"
PYINC="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
[[ -f "$PYINC/Python.h" ]] \
  || die "Python headers not found in $PYINC: install the Debian package 'python3-dev' (apt-get install python3-dev)"
command -v cmake >/dev/null 2>&1 || die "cmake not found: install the Debian package 'cmake' (apt-get install cmake)"
command -v g++ >/dev/null 2>&1 || die "g++ not found: install the Debian package 'g++' (apt-get install g++)"
command -v make >/dev/null 2>&1 || die "make not found: install the Debian package 'make' (apt-get install make)"

hash_files() { cat "$@" 2>/dev/null | sha256sum | cut -d' ' -f1; }

# ---------------------------------------------------------------- 2. venv + packages
if [[ -n "$ROS_SYSTEM" ]]; then
  # shellcheck disable=SC1091
  set +u; source "$ROS_SYSTEM/setup.bash"; set -u
  REQ="$ROOT/requirements/tools.txt"
  VENV_ARGS=(--system-site-packages)
else
  REQ="$ROOT/requirements/lock.txt"
  VENV_ARGS=()
fi
WANT="$(printf '%s\n%s\n%s\n' "$(hash_files "$REQ")" "$("$PY" -c 'import sys; print(sys.version)')" "$ROS_SYSTEM" | sha256sum | cut -d' ' -f1)"
STAMP="$VENV/.blf-installed"

if [[ ! -x "$VENV/bin/python" ]] || ! "$VENV/bin/python" -c 'import sys' >/dev/null 2>&1; then
  say "creating $VENV"
  rm -rf "$VENV"
  "$PY" -m venv "${VENV_ARGS[@]}" "$VENV"
fi
if [[ "$(cat "$STAMP" 2>/dev/null)" != "$WANT" ]]; then
  say "installing pinned packages from ${REQ#"$ROOT"/} (first run: a few minutes)"
  LOG="$VENV/pip-install.log"
  if ! { "$VENV/bin/python" -m pip install --disable-pip-version-check -q "pip==26.3" \
         && "$VENV/bin/python" -m pip install --disable-pip-version-check -q -r "$REQ"; } >"$LOG" 2>&1; then
    tail -n 20 "$LOG" >&2
    die "pip install failed (full log: $LOG)"
  fi
  rm -f "$VENV/.blf-cmake-repaired"
  echo "$WANT" >"$STAMP"
else
  say "packages up to date"
fi

# shellcheck disable=SC1091
set +u; source "$VENV/bin/activate"; set -u

# ---------------------------------------------------------------- 3. repair CMake exports
if [[ -z "$ROS_SYSTEM" && ! -f "$VENV/.blf-cmake-repaired" ]]; then
  python "$ROOT/scripts/repair_wheel_cmake.py" "$VENV" | { [[ $QUIET -eq 1 ]] && cat >/dev/null || sed 's/^/[bootstrap] /'; }
  touch "$VENV/.blf-cmake-repaired"
fi

# ---------------------------------------------------------------- 4. colcon build
cd "$ROOT"
# content hash of every file of a package (tracked by git or not), plus the install stamp;
# blf_sim installs the repository's config/ too (its setup.py), so that folder counts for it
pkg_hash() {
  local extra=()
  [[ "$(basename "$1")" == blf_sim ]] && extra=(config)
  { find "$1" "${extra[@]}" -type f ! -name '*.pyc' ! -path '*/__pycache__/*' -print0 | sort -z | xargs -0 sha256sum
    echo "$WANT"; } | sha256sum | cut -d' ' -f1
}
CHANGED=()
for pkg_xml in src/*/package.xml; do
  pkg_dir="$(dirname "$pkg_xml")"
  pkg="$(basename "$pkg_dir")"
  h="$(pkg_hash "$pkg_dir")"
  if [[ "$(cat "install/.blf-hash-$pkg" 2>/dev/null)" != "$h" || ! -d "install/$pkg" ]]; then
    CHANGED+=("$pkg")
  fi
done
if [[ ${#CHANGED[@]} -gt 0 ]]; then
  say "colcon build: ${CHANGED[*]}"
  if [[ -z "$ROS_SYSTEM" ]]; then
    # the wheels install their CMake configs and ament index under the venv prefix
    export CMAKE_PREFIX_PATH="${CMAKE_PREFIX_PATH:+$CMAKE_PREFIX_PATH:}$VENV"
    export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VENV"
  fi
  LOG="$ROOT/log/bootstrap-build.log"
  mkdir -p "$ROOT/log"
  # a changed package is built afresh: colcon's install step never removes a module that
  # was deleted or moved in src/, and a stale one would still import here (not on a clean clone)
  for pkg in "${CHANGED[@]}"; do
    rm -rf "build/$pkg" "install/$pkg"
  done
  # colcon through the venv's python, so that console scripts get the venv's interpreter
  # in their shebang also where colcon itself comes from /opt/ros (apt)
  if ! python -c 'import sys; from colcon_core.command import main; sys.argv[0] = "colcon"; sys.exit(main())' \
        build --packages-select "${CHANGED[@]}" \
        --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
        --event-handlers console_cohesion- summary- >"$LOG" 2>&1; then
    tail -n 40 "$LOG" >&2
    die "colcon build failed (full log: $LOG)"
  fi
  for pkg in "${CHANGED[@]}"; do
    pkg_hash "src/$pkg" >"install/.blf-hash-$pkg"
  done
  if [[ " ${CHANGED[*]} " == *" blf_core "* ]]; then
    # compile the numba kernels once now (cached beside the installed module), not in
    # the first run's node processes all at once
    say "compiling the kernels (blf_core/kernels/, numba cache)"
    # shellcheck disable=SC1091
    set +u; source "$ROOT/install/setup.bash"; set -u
    python -c 'from blf_core.kernels import warm_up; warm_up()' >>"$LOG" 2>&1 \
      || die "compiling the kernels failed (full log: $LOG)"
  fi
else
  say "workspace up to date"
fi
