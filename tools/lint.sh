#!/usr/bin/env bash
# ruff (lint + format check, ruff.toml) and mypy (mypy.ini) over the repository; `make lint`, and run by
# tools/run_tests.sh. Exit 0 when all are clean. WALKER_LINT_FIX=1: let ruff fix and format in place (mypy
# only checks).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${WALKER_VENV:-$ROOT/.venv}/bin"
cd "$ROOT"
rc=0
if [[ "${WALKER_LINT_FIX:-0}" == 1 ]]; then
  "$BIN/ruff" check --fix . || rc=1
  "$BIN/ruff" format . || rc=1
else
  "$BIN/ruff" check . || rc=1
  "$BIN/ruff" format --check . || rc=1
fi
"$BIN/mypy" || rc=1
exit $rc
