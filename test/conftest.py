"""Test-wide environment: DDS stays on loopback and each pytest process gets its own ROS domain."""

import os

# Set before anything imports rclpy: no DDS traffic leaves this machine, and parallel test runs (or other sessions on
# the same machine) do not see each other's topics.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
