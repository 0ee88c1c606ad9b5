#!/usr/bin/env bash
# Attach extra actors from this machine to a running learner.
#
#   scripts/launch_actors.sh --connect tcp/HOST:7447 --run-id NAME [--num-actors N]
#                            [--envs-per-actor K] [--auth CRED_FILE] [--tls TLS.yaml]
#
# Sets up .venv if needed, then runs `python -m actors` with these options (see
# `python -m actors --help`). The env (layout, randomisation, vehicle) comes from the learner;
# an env flag such as --layout L only says what to expect, and an actor whose flags contradict
# the learner's run is refused with the difference named. The learner must listen on an interface this machine can
# reach (e.g. --listen tcp/0.0.0.0:7447) and, if it requires authentication, the
# credentials file holds one "user:password" line it accepts.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
bash "$ROOT/scripts/setup_env.sh"
cd "$ROOT"
exec "$ROOT/.venv/bin/python" -m actors "$@"
