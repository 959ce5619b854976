#!/usr/bin/env bash
# Every test of the workspace (src/*/test) and tests/, with pytest's summary.
set -eo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=env.sh
source "$ROOT/scripts/env.sh"
cd "$ROOT"
exec python -m pytest -ra "$@" src/hipwalk_control/test src/hipwalk_sim/test src/hipwalk_driver/test src/hipwalk_bringup/test tests
