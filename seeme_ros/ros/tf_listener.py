"""TF in: a listener on /tf and /tf_static for the frame changes of the inputs and the headset pose from TF.

On a full ROS install (tf2_ros importable) lookups go to tf2_ros's ``Buffer`` filled by its ``TransformListener``;
here (the PyPI wheels have no tf2_ros) to ``seeme_ros.live.tf.TfBuffer``, filled by this module's subscriptions.
Either way this module subscribes to /tf and /tf_static itself too, to call ``on_update(stamps_ns, children)`` after
each message (the node turns that into headset poses when ``headset_pose_source`` is ``tf``). QoS as tf2_ros: depth
100, reliable; /tf_static transient-local. Needs tf2_msgs (``make setup`` builds it where it is missing).
"""

from __future__ import annotations

import numpy as np
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from seeme_ros.body.rotations import np_quat_xyzw_to_mat
from seeme_ros.live.tf import Rigid, TfBuffer
from seeme_ros.ros.conversions import stamp_to_ns

try:  # a full ROS install, or the package built by `make setup`
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

try:  # a full ROS install only
    import tf2_ros
except ImportError:
    tf2_ros = None

TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
TF_STATIC_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)  # fmt: skip


class TfListener:
    def __init__(self, node, cache_s: float = 10.0, on_update=None, use_tf2_ros: bool = True):
        if TFMessage is None:
            raise RuntimeError("tf2_msgs is not importable: run `make setup` (it builds tf2_msgs into the venv)")
        self.node = node
        self.on_update = on_update
        self.rejected = 0
        self.last_error = ""
        self.own = TfBuffer(cache_s)  # filled always: the frame tree (root) and the fallback lookups
        self._tf2 = None
        if use_tf2_ros and tf2_ros is not None:  # pragma: no cover - only with a full ROS install
            self._tf2 = tf2_ros.Buffer(cache_time=Duration(seconds=cache_s))
            self._tf2_listener = tf2_ros.TransformListener(self._tf2, node)
        self._subs = [
            node.create_subscription(TFMessage, "/tf", lambda m: self._on_tf(m, False), TF_QOS),
            node.create_subscription(TFMessage, "/tf_static", lambda m: self._on_tf(m, True), TF_STATIC_QOS),
        ]

    @property
    def backend(self) -> str:
        return "tf2_ros" if self._tf2 is not None else "seeme_ros.live.tf"

    def _on_tf(self, msg, static: bool) -> None:
        stamps, children = set(), set()
        for tr in msg.transforms:
            t, q = tr.transform.translation, tr.transform.rotation
            stamp = stamp_to_ns(tr.header.stamp)
            try:
                self.own.set_transform(tr.header.frame_id, tr.child_frame_id, stamp, [t.x, t.y, t.z],
                                       [q.x, q.y, q.z, q.w], static)  # fmt: skip
            except ValueError as exc:
                self.rejected += 1
                self.last_error = str(exc)
                continue
            stamps.add(stamp)
            children.add(tr.child_frame_id)
        if self.on_update is not None and children:
            self.on_update(sorted(stamps), children)

    def root(self, frame: str) -> str:
        return self.own.root(frame)

    def chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the root."""
        return self.own._ancestors(frame)

    def lookup(self, target: str, source: str, stamp_ns: int, own: bool = False) -> Rigid:
        """source -> target coordinates at ``stamp_ns``; LookupError when unavailable. ``own``: from this module's
        buffer even when tf2_ros is used (``on_update`` runs before tf2_ros's listener may have seen the message)."""
        if self._tf2 is None or own:
            return self.own.lookup(target, source, stamp_ns)
        try:  # pragma: no cover - only with a full ROS install
            tr = self._tf2.lookup_transform(target, source, Time(nanoseconds=int(stamp_ns)))
        except tf2_ros.TransformException as exc:  # pragma: no cover
            raise LookupError(str(exc)) from None
        t, q = tr.transform.translation, tr.transform.rotation  # pragma: no cover
        return np_quat_xyzw_to_mat(np.array([q.x, q.y, q.z, q.w])), np.array([t.x, t.y, t.z])  # pragma: no cover

    def destroy(self) -> None:
        for s in self._subs:
            self.node.destroy_subscription(s)
        self._subs = []
