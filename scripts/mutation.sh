#!/usr/bin/env bash
# Mutation testing (mutmut) of the modules whose rules the tests must pin down. Not part of
# the default suite: CPU heavy. Each module runs in its own temporary copy of the work tree
# (mutmut writes mutants/ there; the real tree is never touched) with a short, fast test
# selection, and the kill rate is printed per module.
#
#   scripts/mutation.sh [MODULE ...]     # env rewards stage gae ppo_loss messages commands security export bridge (default: all)
#   MUTATION_JOBS=2 scripts/mutation.sh stage
#   MUTATION_REPORT_ONLY=1 scripts/mutation.sh messages   # summarise the last run again
#
# Output: one line per module "MODULE killed K of N (P%) survived S no_tests T timeout U", the
# surviving mutant names, and mutmut's results in /tmp/minesar-mutation/MODULE/. Survivors that
# are equivalent mutants are listed, with the reason, in docs/testing.md. Needs the "mutation"
# extra (pip install -e '.[mutation]').
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
PY="$ROOT/.venv/bin/python"
MUTMUT="$ROOT/.venv/bin/mutmut"
if [ ! -x "$MUTMUT" ]; then
    echo "mutation.sh: mutmut missing; installing the project's mutation extra" >&2
    "$PY" -m pip install -q -e "$ROOT[mutation]"
fi
JOBS="${MUTATION_JOBS:-2}"
OUT=/tmp/minesar-mutation
mkdir -p "$OUT"

# module -> "file | source paths | tests | mutant-name filter (empty: all of the file's)"
declare -A SPEC=(
    [env]="minesar/sim/env.py|minesar|tests/sim/test_sim_env.py tests/sim/test_episode_rules.py tests/sim/test_env_contract.py tests/sim/test_sim_sensors.py|"
    [rewards]="minesar/sim/rewards.py|minesar|tests/sim/test_sim_rewards.py|"
    [stage]="learner/stage.py|minesar learner|tests/learner/test_stage_controller.py tests/learner/test_algorithm1_core.py|"
    [gae]="learner/gae.py|minesar learner|tests/learner/test_ppo_gae.py|"
    [ppo_loss]="learner/ppo.py|minesar learner|tests/learner/test_ppo_loss.py|learner.ppo.x_clipped_surrogate_loss__mutmut_* learner.ppo.x_clipped_value_loss__mutmut_*"
    [messages]="minesar/wire/messages.py|minesar|tests/wire/test_wire_messages.py|"
    [commands]="minesar/mavlink/commands.py|minesar|tests/mavlink/test_mavlink_commands.py|"
    [security]="minesar/wire/security.py|minesar|tests/wire/test_wire_security.py tests/wire/test_authorization.py::test_no_actor_may_declare_a_queryable_or_reply tests/wire/test_authorization.py::test_dictionary_users_and_actor_ids|"
    [export]="deploy/export.py|minesar deploy|tests/deploy/test_export_rules.py|"
    [bridge]="deploy/bridge.py|minesar deploy|tests/deploy/test_bridge_rules.py|"
)
MODULES=("$@")
[ ${#MODULES[@]} -gt 0 ] || MODULES=(env rewards stage gae ppo_loss messages commands security export bridge)

for m in "${MODULES[@]}"; do
    spec="${SPEC[$m]:-}"
    if [ -z "$spec" ]; then echo "mutation.sh: unknown module $m (known: ${!SPEC[*]})" >&2; exit 2; fi
    IFS='|' read -r file sources tests filter <<<"$spec"
    work="$OUT/$m"
    t0=$(date +%s)
    if [ "${MUTATION_REPORT_ONLY:-0}" != 1 ]; then   # MUTATION_REPORT_ONLY=1: summarise the last run again
    rm -rf "$work"
    mkdir -p "$work"
    # the work tree as it is (tracked and new files, not ignored ones)
    (cd "$ROOT" && git ls-files -co --exclude-standard | grep -v '^runs/' | tar -cf - -T -) | tar -xf - -C "$work"
    {
        echo "[mutmut]"
        echo "source_paths="; for s in $sources; do echo "    $s"; done
        echo "only_mutate=$file"
        echo "pytest_add_cli_args_test_selection="; for t in $tests; do echo "    $t"; done
        echo "also_copy="; echo "    configs"; echo "    models"   # models/: the shipped policies deploy's tests export
    } > "$work/setup.cfg"
    # shellcheck disable=SC2086
    (cd "$work" && "$MUTMUT" run --max-children "$JOBS" $filter > run.log 2>&1) || {
        echo "$m: mutmut failed, see $work/run.log" >&2; tail -20 "$work/run.log" >&2; continue; }
    fi
    (cd "$work" && "$MUTMUT" results --all true > results.txt 2>&1 || true)
    "$PY" - "$work" "$m" "$filter" "$(( $(date +%s) - t0 ))" <<'PY'
import fnmatch, json, re, sys
from pathlib import Path
work, name, filt, secs = Path(sys.argv[1]), sys.argv[2], sys.argv[3].split(), sys.argv[4]
status = {}
for line in (work / "results.txt").read_text().splitlines():
    m = re.match(r"\s*(\S+__mutmut_\d+): (.+)$", line)
    if m:
        status[m.group(1)] = m.group(2).strip()
if filt:
    status = {k: v for k, v in status.items() if any(fnmatch.fnmatch(k, f) for f in filt)}
count = lambda s: sum(v == s for v in status.values())
n, k = len(status), count("killed")
surv = sorted(k_ for k_, v in status.items() if v == "survived")
print(f"{name}: killed {k} of {n} ({100.0 * k / max(n, 1):.1f}%) survived {len(surv)} "
      f"no_tests {count('no tests')} timeout {count('timeout')} ({secs} s)")
# a survivor whose change is only inside string literals (error wording, "XX..XX", upper case) or
# that replaces a raise's message by None: the behaviour is the same, only the text differs
import io, subprocess, tokenize

def strip_strings(code: str) -> str:
    try:
        toks = [t for t in tokenize.generate_tokens(io.StringIO(code.strip() + "\n").readline)
                if t.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.COMMENT)]
    except (tokenize.TokenError, IndentationError, SyntaxError):
        return code
    return " ".join("S" if t.type == tokenize.STRING or t.type == getattr(tokenize, "FSTRING_MIDDLE", -1)
                    else t.string for t in toks)

def text_only(mutant: str) -> bool:
    out = subprocess.run([str(Path(sys.executable).with_name("mutmut")), "show", mutant], cwd=work,
                         capture_output=True, text=True).stdout.splitlines()
    old = [x[1:] for x in out if x.startswith("-") and not x.startswith("---")]
    new = [x[1:] for x in out if x.startswith("+") and not x.startswith("+++")]
    if not old or len(old) != len(new):
        return False
    for a, b in zip(old, new):
        if strip_strings(a) == strip_strings(b):
            continue
        if "raise" in a and "(None)" in b:
            continue
        # WireError("reason", detail) -> WireError("reason", None) / WireError("reason", ): the detail text only
        ra = re.search(r'WireError\(("\w+"), ', a)
        if ra and re.search(r'WireError\(' + re.escape(ra.group(1)) + r', ?(None)?\)', b):
            continue
        return False
    return True

text = [s for s in surv if text_only(s)]
print(f"    of the survivors, {len(text)} change only an error message's text; "
      f"without them: killed {k} of {n - len(text)} ({100.0 * k / max(n - len(text), 1):.1f}%)")
for s in surv:
    print(f"    survived {s}{'  (message text only)' if s in text else ''}")
for s in sorted(k_ for k_, v in status.items() if v == "no tests"):
    print(f"    no tests {s}")
(work / "summary.json").write_text(json.dumps({"module": name, "killed": k, "total": n, "text_only": text,
                                               "status": status}, indent=1))
PY
done
