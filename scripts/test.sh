#!/usr/bin/env bash
# The test command: set up .venv (idempotent) and run the whole test suite
# with DDS on loopback.  Extra arguments go to pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/bootstrap.sh"
cd "$here"
exec bash "$here/scripts/loopback.sh" "$here/.venv/bin/python" -m pytest "$here/test" "$@"
