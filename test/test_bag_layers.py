"""Layers of the bag code: offline bag reading, repair and evaluation need no ROS package (rclpy, message packages);
playback and message-class lookup live in ros/, and the node's parsers are the ones bag evaluation uses."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from test_eval import ckpt, short_episode  # noqa: F401 - fixture

from seeme_ros.data import msgparse
from seeme_ros.eval import bagio
from seeme_ros.eval import inputs as ei
from seeme_ros.ros import conversions, playback

# Any of these imported while reading, repairing or evaluating a bag fails the run below.
_BLOCKER = """
import importlib.abc, sys

class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top == "rclpy" or top.startswith(("rcl", "rosidl", "rmw")) or top.endswith(("_msgs", "_interfaces")):
            raise ImportError(f"ROS package {name} imported (this run has no ROS)")
        return None

sys.meta_path.insert(0, NoRos())
"""


def test_bag_evaluation_and_repair_run_without_any_ros_package(tmp_path, ckpt):  # noqa: F811
    inp = ei.from_episode(short_episode(0, frames=40), interactee="noisy", noise_seed=1)
    bag = tmp_path / "bag"
    bagio.write_eval_bag(inp, bag, "sqlite3")
    (bag / "metadata.yaml").unlink()  # damaged, as after a SIGKILL
    script = _BLOCKER + textwrap.dedent(f"""
        from seeme_ros.cli import bag as bag_cli, eval as eval_cli
        from seeme_ros.eval import bagio
        assert eval_cli.main(["--bag", {str(bag)!r}, "--checkpoint", {str(ckpt)!r}, "--no-progress"]) == 2
        inputs, summary = bagio.read_eval_bag({str(bag)!r}, salvage=True)
        assert summary.frames == 40 and summary.salvaged, summary
        assert bag_cli.main(["reindex", {str(bag)!r}]) == 0
        assert bag_cli.main(["info", {str(bag)!r}]) == 0
        assert eval_cli.main(["--bag", {str(bag)!r}, "--checkpoint", {str(ckpt)!r}, "--settings", "full",
                              "--steps", "2", "--no-progress"]) == 0
        import sys
        ros = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy" or m.split(".")[0].endswith("_msgs"))
        assert not ros, ros
        print("NO-ROS-OK")
    """)
    run = subprocess.run([sys.executable, "-c", script], env=dict(os.environ), capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert run.returncode == 0 and "NO-ROS-OK" in run.stdout, run.stdout + run.stderr


def test_the_node_and_bag_evaluation_share_one_set_of_parsers():
    for name in ("stamp_to_ns", "smpl_from_msg", "pose_from_msg", "cloud_to_xyz"):
        assert getattr(conversions, name) is getattr(msgparse, name)
    assert bagio.mp is msgparse


def test_message_class_lookup_is_in_ros_and_names_what_is_missing():
    from geometry_msgs.msg import PoseStamped

    assert playback.msg_class("geometry_msgs/msg/PoseStamped") is PoseStamped
    for bad in ("nonexistent_msgs/msg/Thing", "geometry_msgs/msg/NoSuchType", "not-a-type"):
        try:
            playback.msg_class(bad)
        except playback.UnknownMessageType as exc:
            assert repr(bad) in str(exc) and "\n" not in str(exc)
        else:
            raise AssertionError(f"{bad} resolved")
