"""The scene cloud of the live window: prepared (voxel-downsampled with open3d) once per cloud, cropped per window.

Owns the cloud's lifetime in the stream: ``Scene`` is one received cloud (world frame) with a version number and its
lazily prepared open3d copy; ``crop`` returns the points in the world box around a window's people (a superset of the
window's exact horizontal crop, which ``window.make_window`` then applies and subsamples).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Scene:
    version: int
    points: np.ndarray  # (M, 3) float32, world, as received
    prepared: object | None = None  # open3d PointCloud, voxel-downsampled
    lock: threading.Lock = field(default_factory=threading.Lock)

    def prepared_cloud(self, max_points: int):
        """The downsampled open3d cloud (prepared on first use, once)."""
        with self.lock:
            if self.prepared is None:
                self.prepared = prepare(self.points, max_points)
            return self.prepared


def prepare(points: np.ndarray, max_points: int):
    """open3d cloud of a world cloud, voxel-downsampled until it has at most ``max_points`` points."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if len(pcd.points) <= max_points:
        return pcd
    pts = np.asarray(pcd.points)
    extent = np.maximum(pts.max(0) - pts.min(0), 1e-3)
    # start at the voxel that would give max_points on a filled surface of this extent, grow until it fits
    voxel = max(float(np.sqrt(np.prod(np.sort(extent)[1:]) / max_points)), 1e-3)
    down = pcd.voxel_down_sample(voxel)
    while len(down.points) > max_points:
        voxel *= 1.5
        down = pcd.voxel_down_sample(voxel)
    return down


def crop(pcd, anchors: np.ndarray, radius: float) -> np.ndarray | None:
    """Points of the open3d cloud inside the world box around the anchors (A, 3) grown by ``radius`` horizontally;
    None when the box is empty."""
    import open3d as o3d

    lo = anchors.min(0) - radius
    hi = anchors.max(0) + radius
    lo[2], hi[2] = -1e6, 1e6  # the window crop is horizontal
    pts = np.asarray(pcd.crop(o3d.geometry.AxisAlignedBoundingBox(lo, hi)).points, np.float32)
    return pts if pts.shape[0] else None
