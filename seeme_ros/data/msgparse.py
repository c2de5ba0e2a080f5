"""Message fields -> numpy, validated: the parsers of the node's input edge, shared with offline bag reading.

Duck-typed over rclpy messages and rosbags' dataclasses alike (attribute access only), so this module imports no ROS
package: ``ros/conversions.py`` re-exports these for the node, ``eval/bagio.py`` calls them on messages deserialised
by rosbags. Every parser raises ``ValueError`` with a reason. Times are integer nanoseconds (``int``).
"""

from __future__ import annotations

import numpy as np

from seeme_ros.body.params import NUM_BETAS, NUM_BODY_JOINTS, SmplSequence

KNOWN_MODELS = ("smpl", "smplh", "smplx")
KNOWN_GENDERS = ("neutral", "female", "male")
# SMPL-H and SMPL-X carry 21 body joints (their hands are separate); the first 21 match SMPL's joints 1..21.
_BODY_POSE_LEN = {"smpl": (NUM_BODY_JOINTS * 3,), "smplh": (63, 69), "smplx": (63, 69)}
MAX_BETAS = 300
# Axis-angle is 2*pi-periodic along its axis: sane sources give |component| <= pi (canonical) and unwrapped ones
# (a heading integrated over turns) stay within a few turns. Four full turns bound every component; at that magnitude
# float32 still resolves 2 microradians, so an accepted value encodes its rotation exactly. Beyond: garbage (1e30).
MAX_ROTATION = 8 * np.pi
MAX_TRANSLATION = 1e4  # m from the frame's origin: farther is no room a headset is in (REP 105 map frames are local)
MAX_BETA = 20.0  # SMPL shape coefficients are in standard deviations of the shape space; |beta| > 20 is no human
MAX_BAD_POINT_FRACTION = 0.01  # a cloud with more non-finite or out-of-range points than this is rejected


# --- time -------------------------------------------------------------------------------------------------------

# sensor_msgs/PointField datatype constants (INT8 = 1 ... FLOAT64 = 8) -> numpy type codes
_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def stamp_to_ns(stamp) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def smpl_from_msg(msg) -> SmplSequence:
    """``seeme_msgs/SmplParams`` -> one-frame ``SmplSequence`` (SMPL layout, frame of ``msg.header.frame_id``).

    Accepts model "smpl" (69 body-pose values) and "smplh"/"smplx" (63 values: the 21 shared body joints; the two SMPL
    hand joints are set to identity). Betas: up to 300 values, the first 10 are kept, missing ones are zero. An empty
    gender means neutral. Raises ValueError for anything else or for non-finite values.
    """
    model = (msg.model or "smpl").lower()
    if model not in KNOWN_MODELS:
        raise ValueError(f"unknown body model {msg.model!r} (expected one of {', '.join(KNOWN_MODELS)})")
    gender = (msg.gender or "neutral").lower()
    if gender not in KNOWN_GENDERS:
        raise ValueError(f"unknown gender {msg.gender!r} (expected one of {', '.join(KNOWN_GENDERS)})")
    body_pose = np.asarray(msg.body_pose, np.float32).reshape(-1)
    if body_pose.size not in _BODY_POSE_LEN[model]:
        allowed = " or ".join(map(str, _BODY_POSE_LEN[model]))
        raise ValueError(f"body_pose has {body_pose.size} values, expected {allowed} for model {model!r}")
    if body_pose.size == 63:
        body_pose = np.concatenate([body_pose, np.zeros(6, np.float32)])
    betas_in = np.asarray(msg.betas, np.float32).reshape(-1)
    if betas_in.size > MAX_BETAS:
        raise ValueError(f"betas has {betas_in.size} values (at most {MAX_BETAS})")
    betas = np.zeros(NUM_BETAS, np.float32)
    n = min(NUM_BETAS, betas_in.size)
    betas[:n] = betas_in[:n]
    go = np.asarray(msg.global_orient, np.float32).reshape(-1)
    tr = np.asarray(msg.transl, np.float32).reshape(-1)
    for name, arr in (("global_orient", go), ("body_pose", body_pose), ("transl", tr), ("betas", betas_in)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has non-finite values")
    for name, arr in (("global_orient", go), ("body_pose", body_pose)):
        if arr.size and np.max(np.abs(arr)) > MAX_ROTATION:
            raise ValueError(f"{name} has an axis-angle component of {np.max(np.abs(arr)):.3g} rad "
                             f"(at most {MAX_ROTATION:.2f} = 4 turns)")  # fmt: skip
    if tr.size and np.max(np.abs(tr)) > MAX_TRANSLATION:
        raise ValueError(f"transl {tr.tolist()} is more than {MAX_TRANSLATION:.0f} m from the frame origin")
    if betas_in.size and np.max(np.abs(betas_in)) > MAX_BETA:
        raise ValueError(f"betas has a value of {np.max(np.abs(betas_in)):.3g} (at most {MAX_BETA:.0f})")
    seq = SmplSequence(go[None], body_pose.reshape(1, NUM_BODY_JOINTS, 3), tr[None], betas, gender, "smpl")
    return seq.validate()


def pose_from_msg(pose) -> tuple[np.ndarray, np.ndarray]:
    """``geometry_msgs/Pose`` -> position (3,) float64, unit quaternion (4,) xyzw. Rejects non-finite / zero quats."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z], np.float64)
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], np.float64)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError("pose has non-finite values")
    if np.max(np.abs(p)) > MAX_TRANSLATION:
        raise ValueError(f"position {p.tolist()} is more than {MAX_TRANSLATION:.0f} m from the frame origin")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 0.1:
        raise ValueError(f"orientation quaternion has norm {n:.3f}, expected 1")
    return p, q / n


def cloud_to_xyz(msg, max_points: int = 5_000_000) -> np.ndarray:
    """``sensor_msgs/PointCloud2`` -> (N, 3) float32 of its finite x, y, z (structured numpy view of the buffer).

    Raises ValueError when x/y/z are missing, the layout is inconsistent, the cloud has more than ``max_points``
    points or no finite point, or when more than 1 % of its points are non-finite or farther than ``MAX_TRANSLATION``
    from the origin (what a wrong ``is_bigendian`` flag gives: the reason then says so when the other byte order reads
    well). Points that are not finite are dropped.
    """
    n = int(msg.width) * int(msg.height)
    if n == 0:
        raise ValueError("point cloud is empty")
    if n > max_points:
        raise ValueError(f"point cloud has {n} points (more than {max_points})")
    fields = {f.name: f for f in msg.fields}
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise ValueError(f"point cloud lacks field(s) {', '.join(missing)} (has: {', '.join(fields) or 'none'})")
    endian = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for c in "xyz":
        f = fields[c]
        if f.datatype not in _DTYPES:
            raise ValueError(f"point field {c!r} has unknown datatype {f.datatype}")
        if f.count != 1:
            raise ValueError(f"point field {c!r} has count {f.count}, expected 1")
        names.append(c)
        formats.append(endian + _DTYPES[f.datatype])
        offsets.append(int(f.offset))
    step = int(msg.point_step)
    itemsize = max(o + np.dtype(fm).itemsize for o, fm in zip(offsets, formats, strict=True))
    if step < itemsize:
        raise ValueError(f"point_step {step} is smaller than the x/y/z layout ({itemsize} bytes)")
    row_step = int(msg.row_step)
    if row_step < step * int(msg.width):
        raise ValueError(f"row_step {row_step} < point_step * width ({step * int(msg.width)})")
    buf = msg.data  # bytes or array.array('B'): both expose the buffer protocol
    if len(buf) < row_step * int(msg.height):
        raise ValueError(f"point cloud data has {len(buf)} bytes, expected {row_step * int(msg.height)}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    if row_step == step * int(msg.width):
        pts = np.frombuffer(buf, dtype=dtype, count=n)
    else:  # padded rows: drop the padding first
        raw = np.frombuffer(buf, np.uint8, count=row_step * int(msg.height)).reshape(int(msg.height), row_step)
        pts = np.frombuffer(np.ascontiguousarray(raw[:, : step * int(msg.width)]).tobytes(), dtype=dtype, count=n)
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], axis=-1).astype(np.float32)
    good = np.all(np.isfinite(xyz), axis=1)
    if not good.any():
        raise ValueError("point cloud has no finite point")
    with np.errstate(invalid="ignore"):
        sane = good & np.all(np.abs(xyz) <= MAX_TRANSLATION, axis=1)
    if np.count_nonzero(~sane) > MAX_BAD_POINT_FRACTION * n:
        why = f"{np.count_nonzero(~sane)} of {n} points are non-finite or farther than {MAX_TRANSLATION:.0f} m"
        swapped = np.stack([pts[c].byteswap() for c in "xyz"], -1)  # the same bytes, the other order
        with np.errstate(invalid="ignore", over="ignore"):
            other_ok = np.count_nonzero(~np.all(np.abs(swapped.astype(np.float64)) <= MAX_TRANSLATION, axis=1))
        if other_ok <= MAX_BAD_POINT_FRACTION * n:
            order = "big" if msg.is_bigendian else "little"
            why += f": is_bigendian says {order}-endian but the data read as the other byte order"
        raise ValueError(why)
    return xyz[good]
