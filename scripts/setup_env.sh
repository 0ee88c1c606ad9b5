#!/usr/bin/env bash
# Create .venv (if missing) and install the project with its dev, tensorboard, bench, deploy and gcs
# extras (MINESAR_EXTRAS overrides the list, e.g. MINESAR_EXTRAS=dev for a lean install).
# Sourced by test.sh and launch_local.sh so both work on a fresh clone.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.minesar-installed"
if [ ! -x "$VENV/bin/python" ]; then
    echo "[setup] creating $VENV" >&2
    python3 -m venv "$VENV"
fi
# Reinstall only when pyproject.toml changed since the last install.
if [ ! -f "$STAMP" ] || [ "$ROOT/pyproject.toml" -nt "$STAMP" ]; then
    echo "[setup] installing torch==2.13.0 (CPU) and the project" >&2
    "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
    # torch first and pinned, so nothing can pull a CUDA build.
    "$VENV/bin/python" -m pip install -q "torch==2.13.0"
    "$VENV/bin/python" -m pip install -q -e "$ROOT[${MINESAR_EXTRAS:-dev,tensorboard,bench,deploy,gcs}]"
    touch "$STAMP"
fi
