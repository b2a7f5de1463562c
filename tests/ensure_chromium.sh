#!/usr/bin/env bash
# Installs Debian's Chromium for the operator-map browser tests (tests/test_operator_map.py)
# where it is missing. Root only (apt); elsewhere it says so and the browser tests skip.
# Playwright drives this Chromium through executable_path and never downloads a browser.
set -euo pipefail
if command -v chromium >/dev/null || [ -n "${LOWOBS_CHROMIUM:-}" ]; then
  exit 0
fi
source "$(dirname "$0")/apt_ensure.sh"
apt_ensure chromium browser
