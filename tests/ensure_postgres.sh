#!/usr/bin/env bash
# Installs Debian's PostgreSQL server for the shared-store tests (tests/test_store.py,
# tests/test_replicas.py) where it is missing. Root only (apt); elsewhere it says so and those
# tests skip. The tests start their own server (initdb into a temporary folder, 127.0.0.1) and
# stop it: nothing here starts a service.
set -euo pipefail
if [ -n "${LOWOBS_POSTGRES_BIN:-}" ] || ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 \
   || command -v initdb >/dev/null; then
  exit 0
fi
source "$(dirname "$0")/apt_ensure.sh"
apt_ensure postgresql Postgres
