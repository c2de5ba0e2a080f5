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

    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if len(pts) > max_points:
        extent = np.maximum(pts.max(0) - pts.min(0), 1e-3)
        # start at the voxel that would give max_points on a filled surface of this extent, grow until it fits
        voxel = max(float(np.sqrt(np.prod(np.sort(extent)[1:]) / max_points)), 1e-3)
        down = voxel_down_sample(pts, voxel)
        while len(down) > max_points:
            voxel *= 1.5
            down = voxel_down_sample(pts, voxel)
        pts = down
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))


def voxel_down_sample(points: np.ndarray, voxel: float) -> np.ndarray:
    """The mean point of every occupied voxel (open3d's ``voxel_down_sample`` rule: the grid starts half a voxel below
    the minimum), sorted by voxel. numpy instead of open3d because open3d holds the GIL for the whole call (850 ms
    for 200,000 points on this project's 2 cores, stalling the executor and the window thread); numpy's sort and
    bincount take about 120 ms here and release it."""
    lo = points.min(0) - voxel / 2
    q = np.floor((points - lo) / voxel).astype(np.int64)
    dims = q.max(0) + 1
    key = (q[:, 0] * dims[1] + q[:, 1]) * dims[2] + q[:, 2]
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inv, points[:, k], len(counts)) for k in range(3)], axis=1)
    return sums / counts[:, None]


def crop(pcd, anchors: np.ndarray, radius: float) -> np.ndarray | None:
    """Points of the open3d cloud inside the world box around the anchors (A, 3) grown by ``radius`` horizontally;
    None when the box is empty."""
    import open3d as o3d

    lo = anchors.min(0) - radius
    hi = anchors.max(0) + radius
    lo[2], hi[2] = -1e6, 1e6  # the window crop is horizontal
    pts = np.asarray(pcd.crop(o3d.geometry.AxisAlignedBoundingBox(lo, hi)).points, np.float32)
    return pts if pts.shape[0] else None
