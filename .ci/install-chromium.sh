#!/usr/bin/env bash
# Headless Chromium for the report's rendered check (tests/test_report_render.py).
# Idempotent and quiet: does nothing if /usr/bin/chromium is already there.
set -euo pipefail
if command -v chromium >/dev/null 2>&1; then
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null 2>&1 && SUDO="sudo" || { echo "install-chromium: need root or sudo" >&2; exit 1; }
fi
export DEBIAN_FRONTEND=noninteractive
LOG="$(mktemp)"
trap 'rm -f "$LOG"' EXIT
if ! { $SUDO apt-get update -qq && $SUDO apt-get install -y -qq --no-install-recommends chromium; } >"$LOG" 2>&1; then
  cat "$LOG" >&2
  echo "install-chromium: apt-get failed" >&2
  exit 1
fi
command -v chromium >/dev/null 2>&1 || { echo "install-chromium: chromium not on PATH after install" >&2; exit 1; }
