#!/usr/bin/env bash
# apt_ensure PACKAGE WHAT: apt-get install Debian's PACKAGE for the tests that need WHAT, as
# root; elsewhere say that those tests will skip. Sourced by tests/ensure_*.sh, which first
# check whether the program is already there.
apt_ensure() {
  if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "ensure_$1: no $1 and no root apt-get: the $2 tests will skip" >&2
    return 0
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -q "$1" >/dev/null \
    || { apt-get update -q >/dev/null && apt-get install -y -q "$1" >/dev/null; }
}
