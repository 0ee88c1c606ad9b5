#!/usr/bin/env bash
# The firmware tests: build ArduCopter SITL if needed (scripts/build_ardupilot.sh; instant when
# built), then run the tests that fly it, plus the ArduPilot tests that need no firmware.
# In the default suite the firmware tests skip, with the reason, when the build is absent.
# Usage: scripts/test_ardupilot.sh [pytest args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup_env.sh"
"$ROOT/scripts/build_ardupilot.sh"
cd "$ROOT"
T0=$(date +%s)
# -rs: a skip would say why; the firmware is built now, so none is expected
"$ROOT/.venv/bin/python" -m pytest -q -rs tests/deploy/test_deploy_ardupilot_sitl.py tests/deploy/test_deploy_ardupilot_bridge.py \
    tests/deploy/test_deploy_mine_json.py tests/deploy/test_deploy_gcs.py "$@"
echo "[test_ardupilot] $(( $(date +%s) - T0 )) s"
