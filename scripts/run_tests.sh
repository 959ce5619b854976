#!/usr/bin/env bash
# Every test of the workspace (src/*/test) and tests/, with pytest's summary.
set -eo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=env.sh
source "$ROOT/scripts/env.sh"
cd "$ROOT"
dirs=()
for d in src/*/test tests; do [ -d "$d" ] && dirs+=("$d"); done
# tests/realtime (the HIL faults with the emulator on the wall clock) needs a quiet
# machine: `make test-hil`. Their host-lockstep twins, tests/test_hil.py, are part of this run.
exec python -m pytest -ra --ignore=tests/realtime "$@" "${dirs[@]}"
