"""RViz markers and TF frames of an estimated skeleton."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Quaternion, Transform, TransformStamped, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from seeme_ros.body.rotations import np_mat_to_quat_xyzw
from seeme_ros.body.skeleton import BONES, JOINT_NAMES

JOINTS_ID, BONES_ID = 0, 1  # stable ids: each message replaces the previous skeleton


def _duration(seconds: float) -> Duration:
    ns = int(round(seconds * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def skeleton_markers(joints, header: Header, lifetime_s: float = 0.5, ns: str = "wearer",
                     color=(0.1, 0.6, 1.0, 1.0)) -> MarkerArray:  # fmt: skip
    """Joints (24, 3) as one SPHERE_LIST and the bones as one LINE_LIST, ids 0 and 1 in namespace ``ns``."""
    pts = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in np.asarray(joints, np.float64)]
    rgba = ColorRGBA(r=color[0], g=color[1], b=color[2], a=color[3])
    common = dict(header=header, ns=ns, action=Marker.ADD, lifetime=_duration(lifetime_s), color=rgba)
    spheres = Marker(id=JOINTS_ID, type=Marker.SPHERE_LIST, scale=Vector3(x=0.05, y=0.05, z=0.05), points=pts, **common)
    spheres.pose.orientation.w = 1.0
    lines = Marker(id=BONES_ID, type=Marker.LINE_LIST, scale=Vector3(x=0.02), **common)
    lines.points = [pts[i] for bone in BONES for i in bone]
    lines.pose.orientation.w = 1.0
    return MarkerArray(markers=[spheres, lines])


def joint_transforms(frame, header: Header, prefix: str = "wearer") -> list[TransformStamped]:
    """One TF per joint (``<prefix>/<joint name>``) in the header's frame, from a ``stream.FrameEstimate``."""
    quats = np_mat_to_quat_xyzw(np.asarray(frame.joint_rots, np.float64))
    out = []
    for name, p, q in zip(JOINT_NAMES, np.asarray(frame.joints, np.float64), quats, strict=True):
        t = Transform(translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                      rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))  # fmt: skip
        out.append(TransformStamped(header=header, child_frame_id=f"{prefix}/{name}", transform=t))
    return out
