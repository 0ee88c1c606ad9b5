#!/usr/bin/env bash
# The main job: the learner service and N actor processes on this machine, over Zenoh.
#
#   scripts/launch_local.sh [--actors N] [--envs-per-actor K] [--config FILE] [--seed S]
#                           [--layout L] [--randomize-obstacles|--randomize-layout|--randomize-mine|--no-randomize]
#                           [--randomize-vehicle] [--run-id NAME] [--listen ENDPOINT] [--resume]
#                           [--max-steps N] [--max-minutes M] [--eval-every-steps N] [--no-curiosity]
#                           [--single-stage] [--auth DICT_FILE --actor-auth CRED_FILE] [--tls TLS.yaml]
#
# With no options it trains the MineSAR recipe (configs/recipe.yaml: the original geometry with
# obstacles, victim distance and start poses redrawn every episode; mirror-equivariant policies and
# the UAV's working curiosity; 3 M env steps), seed 0.
# The env options override the config's env: section; the actors take the env from the learner.
# Sets up .venv if needed, starts `python -m learner` (listening on ENDPOINT, default
# tcp/127.0.0.1:7447) and `python -m actors` (which restarts an actor that dies), shows the
# learner's progress line (and each periodic evaluation), and stops every process it started on
# Ctrl-C or when max_steps is reached. The learner writes a checkpoint on the way out: run again
# with --resume to go on.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ACTORS=()   # default: python -m actors decides from the cores (minesar/machine.py: cores - 1 actors,
ENVS=()     # 16 envs for one actor, else 8 each; on 2 cores 1 x 16, the fastest measured)
CONFIG="$ROOT/configs/recipe.yaml"
LEARNER_ENV=()   # env overrides for the learner; the actors get the env from it
SEED=()
MAX_MINUTES=()
LEARNER_OPTS=()   # other learner options (--eval-every-steps, --no-curiosity, --single-stage)
RUN_ID=local
LISTEN=tcp/127.0.0.1:7447
RESUME=()
MAX_STEPS=()
AUTH=()
ACTOR_AUTH=()
TLS=()
usage() { sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
    case "$1" in
        --actors) ACTORS=(--num-actors "$2"); shift 2 ;;
        --envs-per-actor) ENVS=(--envs-per-actor "$2"); shift 2 ;;
        --config) CONFIG="$2"; shift 2 ;;
        --layout) LEARNER_ENV+=(--layout "$2"); shift 2 ;;
        --randomize-obstacles|--randomize-layout|--randomize-mine|--no-randomize|--randomize-vehicle)
            LEARNER_ENV+=("$1"); shift ;;
        --seed) SEED=(--seed "$2"); shift 2 ;;
        --max-minutes) MAX_MINUTES=(--max-minutes "$2"); shift 2 ;;
        --eval-every-steps) LEARNER_OPTS+=(--eval-every-steps "$2"); shift 2 ;;
        --no-curiosity) LEARNER_OPTS+=(--no-curiosity); shift ;;
        --single-stage) LEARNER_OPTS+=(--single-stage); shift ;;
        --run-id) RUN_ID="$2"; shift 2 ;;
        --listen) LISTEN="$2"; shift 2 ;;
        --resume) RESUME=(--resume); shift ;;
        --max-steps) MAX_STEPS=(--max-steps "$2"); shift 2 ;;
        --auth) AUTH=(--auth "$2"); shift 2 ;;
        --actor-auth) ACTOR_AUTH=(--auth "$2"); shift 2 ;;
        --tls) TLS=(--tls "$2"); shift 2 ;;
        -h|--help) usage; exit 0 ;;
        *) echo "launch_local.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
done
bash "$ROOT/scripts/setup_env.sh"
PY="$ROOT/.venv/bin/python"
cd "$ROOT"
# actors on this machine reach a wildcard listener through loopback
CONNECT="${LISTEN/0.0.0.0/127.0.0.1}"
CONNECT="${CONNECT/\[::\]/127.0.0.1}"

"$PY" -m learner --config "$CONFIG" --run-id "$RUN_ID" --listen "$LISTEN" "${RESUME[@]}" "${MAX_STEPS[@]}" \
    "${SEED[@]}" "${LEARNER_ENV[@]}" "${MAX_MINUTES[@]}" "${LEARNER_OPTS[@]}" "${AUTH[@]}" "${TLS[@]}" &
LEARNER=$!
sleep 2
if ! kill -0 "$LEARNER" 2>/dev/null; then
    wait "$LEARNER" || exit $?
fi
# with --actor-auth the actor ids are USER-0.. (the learner's access control accepts a user's data only there)
PREFIX=(--actor-prefix local)
if [ ${#ACTOR_AUTH[@]} -gt 0 ]; then PREFIX=(); fi
"$PY" -m actors --connect "$CONNECT" --run-id "$RUN_ID" "${ACTORS[@]}" "${ENVS[@]}" \
    "${PREFIX[@]}" "${ACTOR_AUTH[@]}" "${TLS[@]}" &
ACTORS_PID=$!

stop_all() {
    trap - INT TERM
    kill -TERM "$ACTORS_PID" 2>/dev/null || true
    kill -TERM "$LEARNER" 2>/dev/null || true
    wait "$LEARNER" 2>/dev/null || true
    wait "$ACTORS_PID" 2>/dev/null || true
}
trap 'echo "launch_local.sh: stopping (the learner writes a final checkpoint)"; stop_all; exit 130' INT TERM
# the learner ends the run (max_steps); then the actors go too
set +e
wait "$LEARNER"
RC=$?
set -e
kill -TERM "$ACTORS_PID" 2>/dev/null || true
wait "$ACTORS_PID" 2>/dev/null || true
echo "launch_local.sh: run $RUN_ID stopped (learner exit $RC); resume with --resume --run-id $RUN_ID"
exit "$RC"
