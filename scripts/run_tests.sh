#!/usr/bin/env bash
# Every test of the workspace (src/*/test) and tests/, with pytest's summary.
set -eo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=env.sh
source "$ROOT/scripts/env.sh"
cd "$ROOT"
dirs=()
for d in src/*/test tests; do [ -d "$d" ] && dirs+=("$d"); done
# tests/test_hil.py (the HIL faults, emulator in host lockstep) and tests/realtime (the
# same on the wall clock) run separately: `make test-hil`. test_hil.py passes alone, but
# failed 5 of 10 once inside the whole suite (cause not found yet: issue 5).
# tests/test_graph_hardware.py (bringup --hardware through the emulator) is part of this run.
exec python -m pytest -ra --ignore=tests/realtime --ignore=tests/test_hil.py "$@" "${dirs[@]}"
