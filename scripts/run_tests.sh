#!/usr/bin/env bash
# Every test of the workspace (src/*/test) and tests/, with pytest's summary.
set -eo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=env.sh
source "$ROOT/scripts/env.sh"
cd "$ROOT"
dirs=()
for d in src/*/test tests; do [ -d "$d" ] && dirs+=("$d"); done
exec python -m pytest -ra "$@" "${dirs[@]}"
