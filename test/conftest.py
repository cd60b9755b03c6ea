"""Test-wide settings: DDS on loopback and a ROS_DOMAIN_ID of this run's own,
even when pytest is started directly rather than through scripts/test.sh."""
from zshaper_ros.loopback import ensure_loopback_env

ensure_loopback_env(force=True)
