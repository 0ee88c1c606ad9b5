#!/usr/bin/env bash
# Build ArduCopter SITL (the real firmware, board "sitl") from the sources pinned in
# deploy/ardupilot_pins.txt into a cache outside this repository:
#
#     ${MINESAR_CACHE:-$HOME/.cache/minesar}/ardupilot/<main commit>/
#         src/                          the extracted tree (+ submodules), a one-commit git repo (waf runs git)
#         src/build/sitl/bin/arducopter the binary
#         build.log, BUILT              the build's log; the stamp (pins hash, build time)
#     ${MINESAR_CACHE:-$HOME/.cache/minesar}/ardupilot/venv/   the build's Python (empy==3.3.4, ...)
#
# Sources come from local bare git mirrors, one per repository, at
#     ${MINESAR_ARDUPILOT_MIRRORS:-/work/.mirror}/<owner>+<name>/repo     (or <owner>+<name>.git)
# On a machine with GitHub access, make them with
#     git clone --mirror https://github.com/<owner>/<name> "$MIRRORS/<owner>+<name>/repo"
# for each repository listed in deploy/ardupilot_pins.txt (the script prints the commands).
#
# Idempotent: a finished build (stamp matching the pins) returns at once; an interrupted one
# resumes (extraction is redone, waf's build is incremental).
# Usage: scripts/build_ardupilot.sh [--jobs N] [--print-binary] [--check]
#   --check         exit 0 if the binary is built for these pins, 1 otherwise (builds nothing)
#   --print-binary  print the binary's path (after building if needed) and nothing else on stdout
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PINS="$ROOT/deploy/ardupilot_pins.txt"
MIRRORS="${MINESAR_ARDUPILOT_MIRRORS:-/work/.mirror}"
JOBS=2
PRINT_BINARY=0
CHECK=0
while [ $# -gt 0 ]; do
    case "$1" in
        --jobs) JOBS="$2"; shift 2 ;;
        --print-binary) PRINT_BINARY=1; shift ;;
        --check) CHECK=1; shift ;;
        -h|--help) sed -n '2,24p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
[[ "$JOBS" =~ ^[1-9][0-9]*$ ]] || { echo "error: --jobs needs a positive integer, got $JOBS" >&2; exit 2; }
say() { echo "[build_ardupilot] $*" >&2; }

# ---------------------------------------------------------------- pins
PATHS=(); REPOS=(); COMMITS=()
while read -r p r c; do
    [[ -z "$p" || "$p" == \#* ]] && continue
    [[ "$c" =~ ^[0-9a-f]{40}$ ]] || { echo "error: $PINS: bad commit '$c' for $p" >&2; exit 2; }
    PATHS+=("$p"); REPOS+=("$r"); COMMITS+=("$c")
done < "$PINS"
[ "${PATHS[0]}" = "." ] || { echo "error: $PINS: the first entry must be the main tree (.)" >&2; exit 2; }
PINS_HASH="$(grep -v '^#' "$PINS" | awk 'NF' | sha256sum | cut -c1-16)"
CACHE_ROOT="${MINESAR_CACHE:-$HOME/.cache/minesar}/ardupilot"
OUT="$CACHE_ROOT/${COMMITS[0]:0:12}"
SRC="$OUT/src"
BIN="$SRC/build/sitl/bin/arducopter"
STAMP="$OUT/BUILT"

if [ -x "$BIN" ] && [ -f "$STAMP" ] && grep -q "^pins $PINS_HASH\$" "$STAMP"; then
    [ "$CHECK" = 1 ] && exit 0
    say "already built for pins $PINS_HASH: $BIN ($(grep '^seconds' "$STAMP" | cut -d' ' -f2) s when built)"
    [ "$PRINT_BINARY" = 1 ] && echo "$BIN"
    exit 0
fi
[ "$CHECK" = 1 ] && { say "not built: $BIN (pins $PINS_HASH)"; exit 1; }

T0=$(date +%s)
# ---------------------------------------------------------------- mirrors
mirror_of() {  # owner/name -> bare git dir, or empty
    local key="${1/\//+}"
    for d in "$MIRRORS/$key/repo" "$MIRRORS/$key.git" "$MIRRORS/$key"; do
        if [ -d "$d" ] && git --git-dir="$d" rev-parse --git-dir >/dev/null 2>&1; then echo "$d"; return; fi
    done
}
MISSING=0
GITDIRS=()
for i in "${!PATHS[@]}"; do
    d="$(mirror_of "${REPOS[$i]}")"
    if [ -z "$d" ]; then
        say "missing mirror of ${REPOS[$i]} (expected $MIRRORS/${REPOS[$i]/\//+}/repo)"
        say "  get it: git clone --mirror https://github.com/${REPOS[$i]} \"$MIRRORS/${REPOS[$i]/\//+}/repo\""
        MISSING=1
    elif ! git --git-dir="$d" cat-file -e "${COMMITS[$i]}^{commit}" 2>/dev/null; then
        say "mirror $d lacks commit ${COMMITS[$i]} (${REPOS[$i]}): fetch it (git --git-dir=$d fetch origin)"
        MISSING=1
    fi
    GITDIRS+=("$d")
done
[ "$MISSING" = 0 ] || { echo "error: sources missing (set MINESAR_ARDUPILOT_MIRRORS to where the mirrors are)" >&2; exit 3; }
say "sources: ${#PATHS[@]} trees from $MIRRORS; output $OUT"

# ---------------------------------------------------------------- build Python
VENV="$CACHE_ROOT/venv"
if [ ! -f "$VENV/.ok" ]; then
    say "creating the build's Python venv at $VENV (empy==3.3.4: empy 4 breaks the DroneCAN generator)"
    python3 -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q "empy==3.3.4" future lxml pexpect dronecan pymavlink setuptools
    touch "$VENV/.ok"
fi

# ---------------------------------------------------------------- extract
# Blob by blob (git archive fails: the main mirror lacks 15 blobs over 4 MiB, none used by SITL).
if [ ! -f "$OUT/EXTRACTED" ] || ! grep -q "^pins $PINS_HASH\$" "$OUT/EXTRACTED"; then
    say "extracting sources into $SRC"
    rm -rf "$SRC"; mkdir -p "$SRC"
    for i in "${!PATHS[@]}"; do
        "$VENV/bin/python" - "${GITDIRS[$i]}" "${COMMITS[$i]}" "$SRC/${PATHS[$i]}" <<'PY'
import os, subprocess, sys, threading
gitdir, commit, dest = sys.argv[1:4]
ls = subprocess.run(["git", "--git-dir", gitdir, "ls-tree", "-r", "-z", commit], check=True,
                    capture_output=True).stdout.split(b"\0")
entries = []
for e in ls:
    if not e:
        continue
    meta, path = e.split(b"\t", 1)
    mode, kind, sha = meta.split()
    if kind == b"blob":
        entries.append((mode, sha, path.decode()))
cat = subprocess.Popen(["git", "--git-dir", gitdir, "cat-file", "--batch"], stdin=subprocess.PIPE,
                       stdout=subprocess.PIPE)
def feed() -> None:  # in a thread: cat-file's output pipe fills while we are still writing
    cat.stdin.write(b"".join(sha + b"\n" for _, sha, _ in entries))
    cat.stdin.close()
threading.Thread(target=feed, daemon=True).start()
missing = 0
for mode, sha, path in entries:
    header = cat.stdout.readline().split()
    if header[-1] == b"missing":
        missing += 1
        continue
    data = cat.stdout.read(int(header[2]))
    cat.stdout.read(1)
    out = os.path.join(dest, path)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    if mode == b"120000":
        os.symlink(data.decode(), out)
        continue
    with open(out, "wb") as f:
        f.write(data)
    if mode == b"100755":
        os.chmod(out, 0o755)
if cat.wait() != 0:
    sys.exit(f"git cat-file failed in {gitdir}")
print(f"[build_ardupilot]   {dest}: {len(entries) - missing} files"
      + (f", {missing} blobs absent from the mirror (skipped)" if missing else ""), file=sys.stderr)
PY
    done
    # waf asks git for the version: a one-commit repository (empty, so nothing is copied again)
    git -C "$SRC" init -q
    git -C "$SRC" -c user.name=minesar -c user.email=minesar@localhost commit -q --allow-empty \
        -m "ardupilot ${COMMITS[0]} (extracted by scripts/build_ardupilot.sh)"
    echo "pins $PINS_HASH" > "$OUT/EXTRACTED"
    say "extracted in $(( $(date +%s) - T0 )) s"
else
    say "sources already extracted in $SRC"
fi

# ---------------------------------------------------------------- configure + build
export PATH="$VENV/bin:$PATH"
cd "$SRC"
if [ ! -f build/sitl/ap_config.h ] && [ ! -f build/c4che/sitl_cache.py ]; then
    say "./waf configure --board sitl --no-submodule-update --disable-tests --disable-networking"
    python3 ./waf configure --board sitl --no-submodule-update --disable-tests --disable-networking \
        > "$OUT/build.log" 2>&1 || { tail -30 "$OUT/build.log" >&2; echo "error: configure failed (log $OUT/build.log)" >&2; exit 4; }
fi
say "./waf copter -j$JOBS (niced; ~6.5 min on 2 cores; log $OUT/build.log)"
nice -n 10 python3 ./waf copter -j"$JOBS" >> "$OUT/build.log" 2>&1 \
    || { tail -30 "$OUT/build.log" >&2; echo "error: build failed (log $OUT/build.log)" >&2; exit 4; }
[ -x "$BIN" ] || { echo "error: build finished but $BIN is missing" >&2; exit 4; }
SECS=$(( $(date +%s) - T0 ))
printf 'pins %s\nseconds %s\nbuilt %s\nbinary %s\n' "$PINS_HASH" "$SECS" "$(date -u +%FT%TZ)" "$BIN" > "$STAMP"
say "built $BIN in $((SECS / 60)) min $((SECS % 60)) s"
[ "$PRINT_BINARY" = 1 ] && echo "$BIN"
exit 0
