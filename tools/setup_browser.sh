#!/usr/bin/env bash
# Headless Chromium from Debian's packages, for the browser test of the trial report
# (test/test_report.py drives it with playwright-python, executable /usr/bin/chromium).
#
#   tools/setup_browser.sh          (called by tools/run_tests.sh; not needed by `make run`)
#
# Idempotent and fast: nothing is done when /usr/bin/chromium (or WALKER_CHROMIUM) runs. Otherwise
# `apt-get install chromium` when this user may (root, or password-less sudo); else a warning and exit 0:
# the browser test then skips with the reason. WALKER_NO_BROWSER_SETUP=1 skips the install.
set -euo pipefail

CHROMIUM="${WALKER_CHROMIUM:-/usr/bin/chromium}"
log() { echo "[setup_browser] $*" >&2; }

if [[ -x "$CHROMIUM" ]] && "$CHROMIUM" --version >/dev/null 2>&1; then
  exit 0
fi
if [[ "${WALKER_NO_BROWSER_SETUP:-0}" == 1 ]]; then
  log "WALKER_NO_BROWSER_SETUP=1: not installing chromium (the browser test will skip)"
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  log "no apt-get here: install Chromium by hand (WALKER_CHROMIUM=path) for the browser test"
  exit 0
fi
SUDO=()
if [[ $(id -u) -ne 0 ]]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then SUDO=(sudo -n); else
    log "not root and no password-less sudo: run 'apt-get install chromium' as root for the browser test"
    exit 0
  fi
fi
log "installing chromium (Debian package) for the browser test"
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -qq >/dev/null
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends chromium >/dev/null
"$CHROMIUM" --version >&2
