#!/usr/bin/env bash
# Run a command with DDS kept on loopback and a ROS_DOMAIN_ID of its own.
# As root (or where user namespaces are allowed) it runs in a private network
# namespace with only `lo` up; otherwise it restricts discovery to localhost.
set -euo pipefail
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 100) + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
if [ -z "${ZSHAPER_IN_NETNS:-}" ]; then
  for how in "unshare -n" "unshare -rn"; do
    if $how true 2>/dev/null; then
      exec env ZSHAPER_IN_NETNS=1 $how bash -c 'ip link set lo up 2>/dev/null || true; exec "$@"' loopback "$@"
    fi
  done
fi
exec "$@"
