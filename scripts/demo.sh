#!/usr/bin/env bash
# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0
# The demo: set up .venv (idempotent), then run shaper + simulated plant end to
# end (the paper's Fig. 13 stiffness sweep).  Extra arguments go to `zshaper demo`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/bootstrap.sh"
exec bash "$here/scripts/loopback.sh" "$here/.venv/bin/zshaper" demo "$@"
