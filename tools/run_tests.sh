#!/usr/bin/env bash
# Run the test suite in the pip-only ROS 2 environment (normally via `make test`).
#   tools/run_tests.sh [extra pytest arguments]      e.g. tools/run_tests.sh -n 4 -k interfaces
# WALKER_PYTEST_ARGS adds arguments too (e.g. `make test WALKER_PYTEST_ARGS="-n auto"`).
# Exit status: pytest's, except that "no tests collected" (5) counts as a failure, and a broken import
# contract (lint-imports, .importlinter) fails a run that pytest passed.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ENV_FILE="${WALKER_VENV:-$ROOT/.venv}/walker_env.sh"
[[ -f "$ENV_FILE" ]] || { echo "run_tests.sh: $ENV_FILE missing: run 'make setup' first" >&2; exit 1; }
set +u
# shellcheck source=/dev/null
. "$ENV_FILE"
set -u

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   # tests never use DDS beyond this host
unset ROS_STATIC_PEERS
export MPLBACKEND=Agg
export PYTHONDONTWRITEBYTECODE=1

cd "$ROOT"
# the report's browser test needs Chromium (Debian package); fast when it is there
"$ROOT/tools/setup_browser.sh"
# The layer and no-cycle contracts of .importlinter (docs/architecture.md) first, so that pytest's summary is
# the run's last line; a broken contract fails the run.
set +e
lint-imports --no-cache --config "$ROOT/.importlinter"
lint_rc=$?
set -e
if [[ $lint_rc -ne 0 ]]; then
  echo "run_tests.sh: import contracts broken (lint-imports, .importlinter): failing" >&2
fi
# ruff (lint, format) and mypy: tools/lint.sh (`make lint`); a finding fails a run that pytest passed
set +e
"$ROOT/tools/lint.sh"
style_rc=$?
set -e
[[ $style_rc -eq 0 ]] || { echo "run_tests.sh: tools/lint.sh found problems (make lint): failing" >&2; lint_rc=1; }
# --durations: the slowest tests are listed, so a slow or starved CI run says where its time went
# shellcheck disable=SC2086
set +e
# test paths given (tools/run_tests.sh test/test_x.py -k ...): only those; else the whole of test/
targets=(test)
for arg in "$@"; do
  if [[ "$arg" != -* && -e "${arg%%::*}" ]]; then targets=(); break; fi
done
# three pytest-xdist workers unless told otherwise (-n in the arguments or WALKER_PYTEST_ARGS): many tests wait on
# discovery, node start-up and real-time trials, and the third worker computes while they wait (2-core machine:
# docs/setup.md has the figures for two and three workers)
workers=(-n 3)
[[ " ${WALKER_PYTEST_ARGS:-} $* " == *" -n"* || " ${WALKER_PYTEST_ARGS:-} $* " == *" --numprocesses"* ]] && workers=()
python -m pytest -q "${targets[@]}" -p no:cacheprovider --durations=15 "${workers[@]}" ${WALKER_PYTEST_ARGS:-} "$@"
rc=$?
set -e
if [[ $rc -eq 5 ]]; then
  echo "run_tests.sh: no tests were collected: failing" >&2
  exit 1
fi
[[ $rc -ne 0 || $lint_rc -eq 0 ]] || rc=1
exit $rc
