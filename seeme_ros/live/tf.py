"""A small TF buffer without ROS: a tree of frames whose edges are static or timestamped transforms, looked up at a
time by interpolating each edge (linear translation, SLERP rotation) and composing along the tree.

What ``seeme_ros.ros.tf_listener`` fills from /tf and /tf_static where tf2_ros is not importable (the ROS 2 wheels on
PyPI have no tf2_ros); with tf2_ros the listener uses its Buffer instead. Semantics follow tf2: an edge
``parent -> child`` (TransformStamped: header.frame_id = parent, child_frame_id = child) is the child's pose in the
parent, i.e. it maps child coordinates to parent coordinates; each child has one parent; stamp 0 asks for the newest
common time. A lookup outside an edge's samples by more than ``tolerance_ns`` is an extrapolation and raises
``LookupError`` (tf2 refuses extrapolation too; the tolerance absorbs one message of jitter).
"""

from __future__ import annotations

import bisect

import numpy as np

from seeme_ros.body.rotations import np_mat_to_quat_xyzw, np_quat_xyzw_to_mat
from seeme_ros.live.inputs import NS, interp_poses

Rigid = tuple[np.ndarray, np.ndarray]  # (R (3, 3), t (3,)): x_parent = R @ x_child + t


def compose(a: Rigid, b: Rigid) -> Rigid:
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def inverse(a: Rigid) -> Rigid:
    return a[0].T, -a[0].T @ a[1]


class _Edge:
    """Samples of one dynamic edge, sorted by stamp, kept for ``cache_ns``."""

    def __init__(self) -> None:
        self.t: list[int] = []
        self.pos: list[np.ndarray] = []
        self.quat: list[np.ndarray] = []

    def add(self, stamp_ns: int, pos, quat, cache_ns: int) -> None:
        i = bisect.bisect_left(self.t, stamp_ns)
        if i < len(self.t) and self.t[i] == stamp_ns:
            self.pos[i], self.quat[i] = np.asarray(pos, np.float64), np.asarray(quat, np.float64)
        else:
            self.t.insert(i, stamp_ns)
            self.pos.insert(i, np.asarray(pos, np.float64))
            self.quat.insert(i, np.asarray(quat, np.float64))
        k = bisect.bisect_left(self.t, self.t[-1] - cache_ns)
        if k > 1:
            del self.t[: k - 1], self.pos[: k - 1], self.quat[: k - 1]

    def at(self, stamp_ns: int, tolerance_ns: int) -> Rigid:
        if stamp_ns < self.t[0] - tolerance_ns or stamp_ns > self.t[-1] + tolerance_ns:
            first, last = self.t[0] / NS, self.t[-1] / NS
            raise LookupError(f"extrapolation: {stamp_ns / NS:.3f} s is outside [{first:.3f}, {last:.3f}] s")
        i = min(max(bisect.bisect_left(self.t, stamp_ns), 1), len(self.t) - 1)
        lo = max(i - 1, 0)
        times = (np.asarray(self.t[lo : i + 1], np.int64) - self.t[lo]).astype(np.float64) / NS
        p, q = interp_poses(times, np.stack(self.pos[lo : i + 1]), np.stack(self.quat[lo : i + 1]),
                            np.asarray([(stamp_ns - self.t[lo]) / NS]))  # fmt: skip
        return np_quat_xyzw_to_mat(q[0]), p[0]


class TfBuffer:
    def __init__(self, cache_s: float = 10.0, tolerance_s: float = 0.1):
        self.cache_ns = int(cache_s * NS)
        self.tolerance_ns = int(tolerance_s * NS)
        self._parent: dict[str, str] = {}
        self._static: dict[str, Rigid] = {}
        self._dynamic: dict[str, _Edge] = {}

    def set_transform(self, parent: str, child: str, stamp_ns: int, translation, quat_xyzw, static: bool) -> None:
        """One TransformStamped. Raises ValueError for an empty or self-referencing frame, a non-finite value or a
        zero quaternion, or an edge that would close a loop."""
        if not parent or not child or parent == child:
            raise ValueError(f"transform {parent!r} -> {child!r}: frames must be non-empty and differ")
        t = np.asarray(translation, np.float64)
        q = np.asarray(quat_xyzw, np.float64)
        n = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else 0.0
        if not np.all(np.isfinite(t)) or n < 1e-6:
            raise ValueError(f"transform {parent!r} -> {child!r} has non-finite values or a zero quaternion")
        if child in self._ancestors(parent):
            raise ValueError(f"transform {parent!r} -> {child!r} would make a loop in the TF tree")
        if self._parent.get(child) != parent:  # a new parent replaces the edge
            self._static.pop(child, None)
            self._dynamic.pop(child, None)
        self._parent[child] = parent
        if static:
            self._dynamic.pop(child, None)
            self._static[child] = (np_quat_xyzw_to_mat(q / n), t)
        else:
            self._static.pop(child, None)
            self._dynamic.setdefault(child, _Edge()).add(int(stamp_ns), t, q / n, self.cache_ns)

    def _ancestors(self, frame: str) -> list[str]:
        out = [frame]
        while out[-1] in self._parent and len(out) <= len(self._parent):
            out.append(self._parent[out[-1]])
        return out

    def root(self, frame: str) -> str:
        """The root of ``frame``'s tree (``frame`` itself when it has no parent)."""
        return self._ancestors(frame)[-1]

    def frames(self) -> set[str]:
        return set(self._parent) | set(self._parent.values())

    def newest_ns(self, frame: str, up_to: str) -> int | None:
        """The newest common stamp of the dynamic edges between ``frame`` and its ancestor ``up_to``."""
        newest = None
        for f in self._ancestors(frame):
            if f == up_to:
                break
            if f in self._dynamic:
                t = self._dynamic[f].t[-1]
                newest = t if newest is None else min(newest, t)
        return newest

    def _to_ancestor(self, frame: str, ancestor: str, stamp_ns: int) -> Rigid:
        out: Rigid = (np.eye(3), np.zeros(3))
        f = frame
        while f != ancestor:
            edge = self._static.get(f) or self._dynamic[f].at(stamp_ns, self.tolerance_ns)
            out = compose(edge, out)
            f = self._parent[f]
        return out

    def lookup(self, target: str, source: str, stamp_ns: int = 0) -> Rigid:
        """The transform from ``source`` coordinates to ``target`` coordinates at ``stamp_ns`` (0 = the newest time
        every dynamic edge on the path has). Raises LookupError when the frames are not connected or the time is an
        extrapolation."""
        if target == source:
            return np.eye(3), np.zeros(3)
        up_s, up_t = self._ancestors(source), self._ancestors(target)
        common = next((f for f in up_s if f in set(up_t)), None)
        if common is None:
            known = ", ".join(sorted(self.frames())) or "none"
            raise LookupError(f"no TF path from {source!r} to {target!r} (known frames: {known})")
        if stamp_ns == 0:
            stamps = [t for t in (self.newest_ns(source, common), self.newest_ns(target, common)) if t is not None]
            stamp_ns = min(stamps) if stamps else 0
        up = self._to_ancestor(source, common, stamp_ns)
        return compose(inverse(self._to_ancestor(target, common, stamp_ns)), up)


def apply_to_pose(tf: Rigid, position, quat_xyzw) -> tuple[np.ndarray, np.ndarray]:
    """A pose given in the transform's source frame, in its target frame."""
    R = tf[0] @ np_quat_xyzw_to_mat(np.asarray(quat_xyzw, np.float64))
    return tf[0] @ np.asarray(position, np.float64) + tf[1], np_mat_to_quat_xyzw(R)
