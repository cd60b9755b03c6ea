"""Test-wide settings: DDS on loopback and a ROS_DOMAIN_ID of this run's own,
even when pytest is started directly rather than through scripts/test.sh."""
import os

os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
