"""The simulated headset camera: a small depth-shaded mono8 pinhole view of the scene with the interactee's joints
drawn bright (``render_image``), and ``HeadsetCamera``, which renders headset frame i of a ``SyntheticSource``.
Stamps and publishing are the ROS driver's (``ros/demo_nodes.HeadsetDriver``)."""

from __future__ import annotations

import math

import numpy as np

from seeme_ros.body.rotations import np_quat_xyzw_to_mat
from seeme_ros.sim.world import SyntheticSource

IMAGE_SIZE = (64, 48)  # width, height
IMAGE_HFOV_DEG = 64.0
RENDER_POINTS = 3000


def render_image(points_world: np.ndarray, cam_pos, cam_quat, width: int = IMAGE_SIZE[0], height: int = IMAGE_SIZE[1],
                 hfov_deg: float = IMAGE_HFOV_DEG, bright: np.ndarray | None = None) -> np.ndarray:
    """(height, width) uint8 pinhole view from the headset (REP 103 body frame: x forward): brighter = nearer.
    ``bright`` points (e.g. the interactee's joints) are drawn at full brightness as 2x2 dots."""
    img = np.zeros((height, width), np.uint8)
    R = np_quat_xyzw_to_mat(np.asarray(cam_quat, np.float64))
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)

    def project(pts):
        local = (np.asarray(pts, np.float64) - np.asarray(cam_pos, np.float64)) @ R  # rows: R^T (p - c)
        x = local[:, 0]
        ok = x > 0.1
        local, x = local[ok], x[ok]
        u = np.round(width / 2.0 - f * local[:, 1] / x).astype(int)
        v = np.round(height / 2.0 - f * local[:, 2] / x).astype(int)
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        return u[inside], v[inside], x[inside]

    u, v, d = project(points_world)
    order = np.argsort(-d)  # far first, near overwrites
    img[v[order], u[order]] = np.clip(255.0 - 28.0 * d[order], 40.0, 230.0).astype(np.uint8)
    if bright is not None:
        u, v, _ = project(bright)
        for du in (0, 1):
            for dv in (0, 1):
                img[np.minimum(v + dv, height - 1), np.minimum(u + du, width - 1)] = 255
    return img


class HeadsetCamera:
    """Renders the headset's view of a source frame by frame (a fixed random subset of the scene cloud)."""

    def __init__(self, source: SyntheticSource):
        self.source = source
        pts = source.scene_points
        pick = np.random.default_rng(0).choice(len(pts), min(RENDER_POINTS, len(pts)), replace=False)
        self.points = pts[pick]

    def image(self, i: int) -> np.ndarray:
        s = self.source
        return render_image(self.points, s.camera_pos[i], s.camera_quat[i], bright=s.interactee_true_joints[i])
