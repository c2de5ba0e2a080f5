"""Messages <-> numpy at the edge of the node. Every parser validates and raises ``ValueError`` with a reason.

The parsers (``stamp_to_ns``, ``smpl_from_msg``, ``pose_from_msg``, ``cloud_to_xyz``) are ROS-free and live in
``data/msgparse.py``, where offline bag reading uses them too; this module re-exports them and builds the messages.

Times are integer nanoseconds (``int``) inside the package; ``builtin_interfaces/Time`` only at this edge.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_mat_to_quat_xyzw
from seeme_ros.body.skeleton import JOINT_NAMES

# The input parsers are ROS-free (offline bag reading uses them too); the node gets them from here.
from seeme_ros.data.msgparse import (  # noqa: F401
    KNOWN_GENDERS,
    KNOWN_MODELS,
    MAX_BAD_POINT_FRACTION,
    MAX_BETA,
    MAX_BETAS,
    MAX_ROTATION,
    MAX_TRANSLATION,
    cloud_to_xyz,
    pose_from_msg,
    smpl_from_msg,
    stamp_to_ns,
)

# --- time -------------------------------------------------------------------------------------------------------


def ns_to_stamp(ns: int) -> Time:
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_header(stamp_ns: int, frame_id: str) -> Header:
    return Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame_id)


# --- SMPL ---------------------------------------------------------------------------------------------------------


def smpl_to_msg(seq: SmplSequence, index: int, header: Header, msg_cls=None):
    """Frame ``index`` of ``seq`` as ``seeme_msgs/SmplParams`` (model "smpl", 69 body-pose values)."""
    if msg_cls is None:
        from seeme_msgs.msg import SmplParams as msg_cls
    msg = msg_cls()
    msg.header = header
    msg.model = "smpl"
    msg.gender = seq.gender
    msg.betas = np.asarray(seq.betas, np.float32).reshape(-1).tolist()
    msg.global_orient = np.asarray(seq.global_orient[index], np.float32)
    msg.body_pose = np.asarray(seq.body_pose[index], np.float32).reshape(-1).tolist()
    msg.transl = np.asarray(seq.transl[index], np.float32)
    return msg


# --- poses --------------------------------------------------------------------------------------------------------


def pose_to_msg(position, quat_xyzw) -> Pose:
    p = np.asarray(position, np.float64)
    q = np.asarray(quat_xyzw, np.float64)
    pose = Pose()
    pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    pose.orientation = Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
    return pose


# --- point clouds -------------------------------------------------------------------------------------------------

def xyz_to_cloud(points, header: Header) -> PointCloud2:
    """(N, 3) -> dense unordered ``sensor_msgs/PointCloud2`` with float32 x, y, z."""
    pts = np.ascontiguousarray(np.asarray(points, np.float32).reshape(-1, 3))
    msg = PointCloud2()
    msg.header = header
    msg.height = 1
    msg.width = int(pts.shape[0])
    msg.fields = [PointField(name=c, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, c in enumerate("xyz")]
    msg.is_bigendian = False
    msg.point_step = 12
    msg.row_step = 12 * msg.width
    msg.is_dense = True
    msg.data = pts.tobytes()
    return msg


# --- outputs ------------------------------------------------------------------------------------------------------


def wearer_estimate_msg(frame, header: Header, msg_cls=None):
    """A ``stream.FrameEstimate`` (world frame) -> ``seeme_msgs/WearerEstimate``."""
    if msg_cls is None:
        from seeme_msgs.msg import WearerEstimate as msg_cls
    from seeme_msgs.msg import SmplParams

    msg = msg_cls()
    msg.header = header
    msg.smpl = smpl_to_msg(frame.smpl, 0, header, SmplParams)
    msg.joint_names = list(JOINT_NAMES)
    msg.joints = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in np.asarray(frame.joints, np.float64)]
    quats = np_mat_to_quat_xyzw(np.asarray(frame.joint_rots, np.float64))
    msg.joint_orientations = [Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])) for q in quats]
    msg.joint_std = np.asarray(frame.joint_std, np.float32).reshape(-1).tolist()
    if frame.samples is not None:
        msg.samples = [smpl_to_msg(frame.samples, k, header, SmplParams) for k in range(len(frame.samples))]
    msg.interactee_id = frame.interactee_id
    msg.used_interactee = bool(frame.used_interactee)
    msg.used_scene = bool(frame.used_scene)
    return msg


def joints_pose_array(frame, header: Header) -> PoseArray:
    """Joint positions and global orientations of one frame as ``geometry_msgs/PoseArray``."""
    quats = np_mat_to_quat_xyzw(np.asarray(frame.joint_rots, np.float64))
    out = PoseArray(header=header)
    out.poses = [pose_to_msg(p, q) for p, q in zip(np.asarray(frame.joints, np.float64), quats, strict=True)]
    return out
