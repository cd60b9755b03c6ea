#!/usr/bin/env bash
# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0
# The test command: set up .venv (idempotent) and run the test suite with DDS
# on loopback.  Extra arguments go to pytest; when they name test files or
# folders, only those run, otherwise the whole suite under test/.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/bootstrap.sh"
cd "$here"
# bytecode caches (pytest's rewritten asserts too) spare the quick loop seconds of compiling
unset PYTHONDONTWRITEBYTECODE
paths=()
for arg in "$@"; do
  case "$arg" in
    -*) ;;
    *) if [ -e "${arg%%::*}" ]; then paths+=("$arg"); fi ;;
  esac
done
[ "${#paths[@]}" -gt 0 ] || set -- "$here/test" "$@"
exec bash "$here/scripts/loopback.sh" "$here/.venv/bin/python" -m pytest "$@"
