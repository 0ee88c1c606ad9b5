#!/usr/bin/env bash
# Soak: scripts/launch_local.sh for 30 minutes under faults, then a report.
#
#   scripts/soak.sh [--minutes 30] [--kill-every 3] [--poison-every 5] [--actors 2] [--flood-at 5]
#                   [--envs-per-actor 8] [--config FILE] [--single-stage] [--run-id NAME] [--port P]
#
# One actor is SIGKILLed every 3 minutes, a poisoned weights message is published every
# 5 minutes, the learner is flooded once (minute 5: 600 unknown ids x 4 x 1 MiB), and the
# learner is SIGTERMed and resumed once (at half time). Checks learner and actor RSS growth
# after a 10-minute warm-up (rss.csv, rss.png; python -m experiments.soak --help for the
# limits), the flood's peak, samples lost beyond those in flight,
# policy version and stage across the restart, and actors rejoining. Exit 1 if a check
# fails. Not part of the test suite (it runs for --minutes).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
bash "$ROOT/scripts/setup_env.sh"
cd "$ROOT"
exec "$ROOT/.venv/bin/python" -m experiments.soak "$@"
