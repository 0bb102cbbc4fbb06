#!/usr/bin/env bash
# The README's test command: system packages, a virtual environment with simpact[dev], then the test suite.
# Extra arguments go to pytest (e.g. `bash scripts/test.sh -m slow` runs the slow tests).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_system_deps.sh
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e '.[dev]'
export WARP_CACHE_PATH="${WARP_CACHE_PATH:-$PWD/.warp_cache}"
set +e
.venv/bin/python -m pytest "$@"
rc=$?
set -e
# pytest exits 5 when a marker selects no test; that is not a failure of the suite.
[ "$rc" -eq 5 ] && rc=0
exit "$rc"
