"""Everything the node publishes per frame: /wearer/estimate, /wearer/joints, and for the newest frame of a window
/wearer/markers and /tf (joint frames, when tf2_msgs is importable).

Owns the output publishers and the rule that markers and TF follow the newest published frame (frames published from
the latest window skip them: they would double the callback's time; markers and TF then follow the windows).
"""

from __future__ import annotations

import threading
import time

from geometry_msgs.msg import PoseArray
from visualization_msgs.msg import MarkerArray

from seeme_ros.ros import conversions as cv
from seeme_ros.ros import qos
from seeme_ros.ros.markers import joint_transforms, skeleton_markers

try:  # a full ROS install, or the package built by `make setup`
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None


class EstimatePublisher:
    def __init__(self, node, lifecycle: bool, world_frame: str, on_published=None):
        from seeme_msgs.msg import WearerEstimate

        make_pub = node.create_lifecycle_publisher if lifecycle else node.create_publisher
        self.node = node
        self.lifecycle = lifecycle
        self.world_frame = world_frame
        self.marker_lifetime = 0.5
        self._msg_cls = WearerEstimate
        self._on_published = on_published  # (latency_ms) per estimate
        self._lock = threading.Lock()
        self._marker_stamp = -1
        self.pubs = {
            "estimate": make_pub(WearerEstimate, "/wearer/estimate", qos.ESTIMATE),
            "joints": make_pub(PoseArray, "/wearer/joints", qos.ESTIMATE),
            "markers": make_pub(MarkerArray, "/wearer/markers", qos.MARKERS),
        }
        if TFMessage is not None:
            self.pubs["tf"] = make_pub(TFMessage, "/tf", qos.ESTIMATE)

    def forget_newest(self) -> None:
        """After a window reset: markers / TF follow the new timeline from its first frame."""
        with self._lock:
            self._marker_stamp = -1

    def publish(self, frames_, visuals: bool = True) -> None:
        pubs = self.pubs
        for f in frames_:
            header = cv.make_header(f.stamp_ns, self.world_frame)
            msg = cv.wearer_estimate_msg(f, header, self._msg_cls)
            latency = (time.monotonic() - f.arrival) * 1e3
            msg.latency_ms = float(latency)
            pubs["estimate"].publish(msg)
            pubs["joints"].publish(cv.joints_pose_array(f, header))
            if self._on_published is not None:
                self._on_published(latency)
        if not visuals or not frames_:
            return
        last = frames_[-1]
        with self._lock:
            if last.stamp_ns <= self._marker_stamp:
                return
            self._marker_stamp = last.stamp_ns
        header = cv.make_header(last.stamp_ns, self.world_frame)
        pubs["markers"].publish(skeleton_markers(last.joints, header, self.marker_lifetime))
        if "tf" in pubs:
            pubs["tf"].publish(TFMessage(transforms=joint_transforms(last, header, "wearer")))

    def destroy(self) -> None:
        for p in self.pubs.values():
            if self.lifecycle:
                self.node.destroy_lifecycle_publisher(p)
            else:
                self.node.destroy_publisher(p)
        self.pubs = {}
