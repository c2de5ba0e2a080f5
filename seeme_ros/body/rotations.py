"""Rotation conversions: thin wrappers over roma (torch, any batch shape) and numpy ones over scipy's Rotation.

Conventions: axis-angle vectors in radians; quaternions (x, y, z, w) as in ROS and roma; the 6D representation is the
first two *columns* of the rotation matrix, concatenated: ``[R[:, 0], R[:, 1]]`` (Zhou et al. 2019), decoded by
Gram-Schmidt (``roma.special_gramschmidt``).
"""

from __future__ import annotations

import numpy as np
import roma
import torch
from scipy.spatial.transform import Rotation


def aa_to_mat(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle (..., 3) -> rotation matrices (..., 3, 3)."""
    return roma.rotvec_to_rotmat(aa)


def mat_to_aa(mat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> axis-angle (..., 3), angle in [0, pi]."""
    return roma.rotmat_to_rotvec(mat)


def mat_to_6d(mat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> 6D (..., 6) = first column then second column."""
    return mat[..., :, :2].transpose(-1, -2).reshape(*mat.shape[:-2], 6)


def sixd_to_mat(x: torch.Tensor) -> torch.Tensor:
    """6D (..., 6) laid out as in ``mat_to_6d`` -> rotation matrices (..., 3, 3) by Gram-Schmidt."""
    cols = x.reshape(*x.shape[:-1], 2, 3).transpose(-1, -2)  # (..., 3, 2)
    return roma.special_gramschmidt(cols, epsilon=1e-8)


def quat_xyzw_to_mat(q: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) xyzw (normalised here) -> rotation matrices (..., 3, 3)."""
    return roma.unitquat_to_rotmat(roma.quat_normalize(q))


def mat_to_quat_xyzw(mat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) xyzw, sign chosen with w >= 0."""
    q = roma.rotmat_to_unitquat(mat)
    return torch.where(q[..., 3:] < 0, -q, q)


# ---- numpy helpers (float64 inside; float32 inputs give float32 outputs, everything else float64) ----------------
# scipy's Rotation (compiled, numpy in and out) rather than a torch round trip per call: these run per window on the
# live path, where a torch call costs more in Python overhead than the math itself. Matrices must be rotations (up to
# float32 rounding, e.g. products of rotations): they are not re-orthonormalised (``assume_valid``: scipy's check and
# projection cost 6-14x the conversion, 0.17 vs 0.03 ms for 24 matrices, AMD EPYC, load under 1).


def _out_dtype(x: np.ndarray):
    return np.float32 if x.dtype == np.float32 else np.float64


def _rot(x: np.ndarray, tail: int, make) -> tuple[Rotation, tuple]:
    """A flat scipy Rotation of ``x`` (..., *tail shape) and the batch shape to restore."""
    batch = x.shape[: x.ndim - tail]
    flat = x.reshape((-1,) + x.shape[x.ndim - tail :]).astype(np.float64)
    return make(flat), batch


def _rotvec_to_quat(rv: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 4) unit quaternions xyzw. scipy's from_rotvec / as_rotvec cost ~0.45 us per
    rotation (2.6 ms for a window's 5760) against ~0.1 us for these two and its quaternion <-> matrix conversions."""
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < 1e-6  # sin(x/2)/x by its series: no 0/0
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([rv * k, np.cos(half)], -1)


def _quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions xyzw -> (..., 3) axis-angle, angle in [0, pi]."""
    q = np.where(q[..., 3:] < 0, -q, q)
    n = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(n, q[..., 3:])
    small = n < 1e-9  # angle / sin(angle / 2) -> 2 / w
    return q[..., :3] * np.where(small, 2.0 / np.where(small, q[..., 3:], 1.0), angle / np.where(small, 1.0, n))


def np_aa_to_mat(aa) -> np.ndarray:
    aa = np.asarray(aa)
    r, batch = _rot(aa, 1, lambda flat: Rotation.from_quat(_rotvec_to_quat(flat)))
    return r.as_matrix().reshape(batch + (3, 3)).astype(_out_dtype(aa))


def _from_rotmats(flat: np.ndarray) -> Rotation:
    return Rotation.from_matrix(flat, assume_valid=True)


def np_mat_to_aa(mat) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> axis-angle (..., 3), angle in [0, pi]."""
    mat = np.asarray(mat)
    r, batch = _rot(mat, 2, _from_rotmats)
    return _quat_to_rotvec(r.as_quat()).reshape(batch + (3,)).astype(_out_dtype(mat))


def np_quat_xyzw_to_mat(q) -> np.ndarray:
    """Quaternions (..., 4) xyzw (normalised here) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q)
    r, batch = _rot(q, 1, Rotation.from_quat)
    return r.as_matrix().reshape(batch + (3, 3)).astype(_out_dtype(q))


def np_mat_to_quat_xyzw(mat) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) xyzw with w >= 0."""
    mat = np.asarray(mat)
    r, batch = _rot(mat, 2, _from_rotmats)
    return r.as_quat(canonical=True).reshape(batch + (4,)).astype(_out_dtype(mat))


def np_mat_to_6d(mat) -> np.ndarray:
    mat = np.asarray(mat)
    return np.swapaxes(mat[..., :, :2], -1, -2).reshape(mat.shape[:-2] + (6,)).astype(_out_dtype(mat))


def np_sixd_to_mat(x) -> np.ndarray:
    x = np.asarray(x)
    return sixd_to_mat(torch.from_numpy(x.astype(np.float64))).numpy().astype(_out_dtype(x))


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    """SVD projection of 3x3 matrices (..., 3, 3) onto SO(3) (determinant fixed to +1): the exact chordal-mean
    projection, for the few means where ``polar`` does not converge."""
    u, _, vt = np.linalg.svd(np.asarray(m, np.float64))
    u[..., :, -1] *= np.sign(np.linalg.det(u @ vt))[..., None]
    return (u @ vt).astype(m.dtype)


def slerp_resample(times, rotvecs, new_times) -> np.ndarray:
    """Resample a rotation track at ``new_times`` by geodesic (SLERP) interpolation on SO(3).

    times (T,) strictly increasing; rotvecs (T, ..., 3) axis-angle; new_times (S,). Each output lies on the shortest
    geodesic between the two bracketing samples, ``R = R_i exp(w log(R_i^T R_{i+1}))``; times outside
    [times[0], times[-1]] take the first / last sample. Returns (S, ..., 3) axis-angle, float64 (float32 for float32
    input).
    """
    times = np.asarray(times, np.float64)
    new_times = np.asarray(new_times, np.float64)
    rv = np.asarray(rotvecs)
    if times.ndim != 1 or rv.shape[0] != times.shape[0] or rv.shape[-1] != 3:
        raise ValueError(f"slerp_resample: times {times.shape} and rotvecs {rv.shape} do not match (T,), (T, ..., 3)")
    if times.shape[0] > 1 and np.any(np.diff(times) <= 0):
        raise ValueError("slerp_resample: times must be strictly increasing")
    if times.shape[0] == 1:
        return np.repeat(rv[:1], new_times.shape[0], axis=0).astype(_out_dtype(rv))
    t = np.clip(new_times, times[0], times[-1])
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.shape[0] - 2)
    w = (t - times[i]) / (times[i + 1] - times[i])
    inner = rv.shape[1:-1]
    q = _rotvec_to_quat(rv.astype(np.float64))
    q0, q1 = q[i], q[i + 1]  # (S, ..., 4)
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # the shortest arc
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    wt = w.reshape((-1,) + (1,) * (q0.ndim - 1))
    sin = np.sin(theta)
    small = sin < 1e-9  # (nearly) equal rotations: linear blend, renormalised below
    a = np.where(small, 1.0 - wt, np.sin((1.0 - wt) * theta) / np.where(small, 1.0, sin))
    b = np.where(small, wt, np.sin(wt * theta) / np.where(small, 1.0, sin))
    qt = a * q0 + b * q1
    qt /= np.linalg.norm(qt, axis=-1, keepdims=True)
    return _quat_to_rotvec(qt).reshape((new_times.shape[0],) + inner + (3,)).astype(_out_dtype(rv))


def yaw_matrix(yaw):
    """Rotation(s) about +z by ``yaw`` radians: (...,) -> (..., 3, 3). Torch in -> torch out, else numpy float64."""
    if isinstance(yaw, torch.Tensor):
        c, s = torch.cos(yaw), torch.sin(yaw)
        z, o = torch.zeros_like(yaw), torch.ones_like(yaw)
        return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(*yaw.shape, 3, 3)
    yaw = np.asarray(yaw, np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(yaw.shape + (3, 3))


def yaw_of(mat):
    """Heading about +z (radians) of each matrix's x axis (its first column) projected on the xy plane.

    (..., 3, 3) -> (...,); torch or numpy like the input. Returns atan2(0, 0) = 0 when the x axis is vertical.
    """
    if isinstance(mat, torch.Tensor):
        return torch.atan2(mat[..., 1, 0], mat[..., 0, 0])
    mat = np.asarray(mat)
    return np.arctan2(mat[..., 1, 0], mat[..., 0, 0])
