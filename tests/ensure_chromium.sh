#!/usr/bin/env bash
# Installs Debian's Chromium for the operator-map browser tests (tests/test_operator_map.py)
# where it is missing. Root only (apt); elsewhere it says so and the browser tests skip.
# Playwright drives this Chromium through executable_path and never downloads a browser.
set -euo pipefail
if command -v chromium >/dev/null || [ -n "${LOWOBS_CHROMIUM:-}" ]; then
  exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
  echo "ensure_chromium: no chromium and no root apt-get: the browser tests will skip" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get install -y -q chromium >/dev/null \
  || { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; }
