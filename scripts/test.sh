#!/usr/bin/env bash
# The README's test command: system packages, a virtual environment with simpact[dev] at the locked versions
# (constraints.txt), then the test suite. Extra arguments go to pytest (`bash scripts/test.sh -m slow` runs the
# slow tests). SIMPACT_TEST_NO_INSTALL=1 skips the installs (a venv that is already set up); SIMPACT_VENV names
# another venv than .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${SIMPACT_VENV:-.venv}"
if [ "${SIMPACT_TEST_NO_INSTALL:-0}" != 1 ]; then
  bash scripts/install_system_deps.sh
  [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
  "$venv/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
  "$venv/bin/python" -m pip install -q -e '.[dev]' -c constraints.txt
fi
export WARP_CACHE_PATH="${WARP_CACHE_PATH:-$PWD/.warp_cache}"
# pytest's own exit status, 5 (no test collected) included: a selection that runs nothing is not a pass.
exec "$venv/bin/python" -m pytest "$@"
