#!/usr/bin/env bash
# Every test of the workspace (src/*/test) and tests/, with pytest's summary.
set -eo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=env.sh
source "$ROOT/scripts/env.sh"
cd "$ROOT"
dirs=()
for d in src/*/test tests; do [ -d "$d" ] && dirs+=("$d"); done
# tests/realtime (hardware in the loop on the wall clock: its assertions need a quiet
# machine) runs separately: `make test-hil`. tests/test_hil.py (the same faults with the
# emulator in host lockstep, independent of the load) and tests/test_graph_hardware.py
# (bringup --hardware through the emulator) are part of this run.
exec python -m pytest -ra --ignore=tests/realtime "$@" "${dirs[@]}"
