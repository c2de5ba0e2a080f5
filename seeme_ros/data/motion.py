"""Procedural SMPL motion on the built-in skeleton: poses, gait, sitting, gaze, gestures, arm IK and the root solver.

Everything here works in the *room frame* (z up, floor at z = 0) and in a per-person *body frame* (x forward, y left,
z up, pelvis at the origin), which is the room frame rotated by the person's heading ``psi`` about z. Local joint
rotations are built from angles about the joint's canonical SMPL axes (y up, facing +z, left +x) composed as
``R = Ry(y) @ Rx(x) @ Rz(z)``; angles are given for the left side and mirrored for the right (y and z negated):
hip / knee / ankle / spine / neck / head flexion is about x (hip flexion negative, knee flexion positive, head nod
positive), head turn left is +y, a left arm hangs down with the shoulder at z < 0, a left elbow flexes at y < 0.

Root motion is never drawn independently of the legs: per frame a support point (the stance ankle, or the mean of both
ankles when standing or sitting) is pinned to the floor and the root's horizontal motion is whatever keeps it still
(`integrate_root`), and the root height puts the lowest sole on the floor. Walking therefore has no foot skating.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from seeme_ros.body import rotations as rot
from seeme_ros.body import skeleton as sk
from seeme_ros.body.fk import BuiltinSkeleton

J = sk.JOINT_INDEX
NJ = sk.NUM_JOINTS
LEFT_ANKLE, RIGHT_ANKLE = J["left_ankle"], J["right_ankle"]
LEFT_FOOT, RIGHT_FOOT = J["left_foot"], J["right_foot"]
HEAD = J["head"]
# index of the right-side joint for each left-side joint
_MIRROR = {J[n]: J["right_" + n[5:]] for n in sk.JOINT_NAMES if n.startswith("left_")}
SUPPORT_LEFT, SUPPORT_RIGHT, SUPPORT_BOTH = 0, 1, 2

_MODEL = BuiltinSkeleton()
# body frame (x forward, y left, z up) from SMPL canonical (y up, +z forward, +x left): Rz(90 deg) @ Rx(90 deg)
BASE = rot.yaw_matrix(np.pi / 2) @ rot.np_aa_to_mat(np.array([np.pi / 2, 0.0, 0.0]))


# ---- rotations from angles ----------------------------------------------------------------------------------------


def euler_mats(e: np.ndarray) -> np.ndarray:
    """Angles (..., 3) about x, y, z -> rotation matrices (..., 3, 3) ``Ry(y) @ Rx(x) @ Rz(z)``."""
    e = np.asarray(e, np.float64)
    c, s = np.cos(e), np.sin(e)
    cx, cy, cz = c[..., 0], c[..., 1], c[..., 2]
    sx, sy, sz = s[..., 0], s[..., 1], s[..., 2]
    # product of the three elementary rotations, written out
    out = np.empty(e.shape[:-1] + (3, 3))
    out[..., 0, 0] = cy * cz + sy * sx * sz
    out[..., 0, 1] = -cy * sz + sy * sx * cz
    out[..., 0, 2] = sy * cx
    out[..., 1, 0] = cx * sz
    out[..., 1, 1] = cx * cz
    out[..., 1, 2] = -sx
    out[..., 2, 0] = -sy * cz + cy * sx * sz
    out[..., 2, 1] = sy * sz + cy * sx * cz
    out[..., 2, 2] = cy * cx
    return out


def mirror_left_to_right(e: np.ndarray) -> None:
    """In place: copy the left joints' angles (T, 24, 3) to the right joints, mirrored (y and z negated)."""
    for left, right in _MIRROR.items():
        e[:, right] = e[:, left] * np.array([1.0, -1.0, -1.0])


def slerp_mats(r0: np.ndarray, r1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Geodesic blend of rotation matrices (..., 3, 3) with weights w (...,) in [0, 1]."""
    rel = rot.np_mat_to_aa(np.swapaxes(r0, -1, -2) @ r1)
    return r0 @ rot.np_aa_to_mat(rel * np.asarray(w)[..., None])


def fk_body(local: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """FK in the body frame: local rotations (T, 24, 3, 3) (index 0 = pelvis relative to BASE) -> joints (T, 24, 3)
    relative to the pelvis and global rotations (T, 24, 3, 3), both in the body frame (x forward, y left, z up)."""
    local = np.array(local, np.float64)
    local[:, 0] = BASE @ local[:, 0]
    go = rot.np_mat_to_aa(local[:, 0])
    bp = rot.np_mat_to_aa(local[:, 1:])
    betas = sk.betas_for_height(height).astype(np.float64)
    with torch.no_grad():
        joints, rots = _MODEL.forward(
            torch.from_numpy(go), torch.from_numpy(bp), torch.zeros(len(go), 3, dtype=torch.float64),
            torch.from_numpy(betas),
        )
    return joints.numpy(), rots.numpy()


# ---- people -------------------------------------------------------------------------------------------------------


@dataclass
class Person:
    """Body size, walking speed and movement style of one synthetic person."""

    height: float
    speed: float  # preferred walking speed, m/s
    stride: float  # gait amplitude scale (hip sweep), multiplied by ``stride_scale(speed)``
    knee_lift: float  # swing knee flexion scale
    arm_swing: float
    arm_hang: float  # shoulder angle from the T-pose down (rad)
    elbow_rest: float
    stance_width: float  # hip abduction (rad)
    lean: float  # forward trunk lean (rad)
    gesture_amp: float
    gesture_rate: float  # Hz
    nod_amp: float  # rad
    right_handed: bool
    listen_clasp: bool  # listener holds the hands in front instead of letting the arms hang

    def stride_scale(self, speed: float) -> float:
        """Gait amplitude at a walking speed: slow walkers take shorter steps (and a lower cadence)."""
        return self.stride * float(np.clip(0.45 + 0.45 * speed, 0.65, 1.15))

    @property
    def betas(self) -> np.ndarray:
        return sk.betas_for_height(self.height)

    @property
    def arm_length(self) -> float:
        r = sk.rest_joints(self.height)
        return float(np.linalg.norm(r[J["left_elbow"]] - r[J["left_shoulder"]])
                     + np.linalg.norm(r[J["left_wrist"]] - r[J["left_elbow"]]))

    @classmethod
    def sample(cls, rng: np.random.Generator, height_range, speed_range) -> Person:
        return cls(
            height=float(rng.uniform(*height_range)),
            speed=float(rng.uniform(*speed_range)),
            stride=float(rng.uniform(0.9, 1.1)),
            knee_lift=float(rng.uniform(0.85, 1.15)),
            arm_swing=float(rng.uniform(0.5, 1.3)),
            arm_hang=float(rng.uniform(1.33, 1.5)),
            elbow_rest=float(rng.uniform(0.12, 0.4)),
            stance_width=float(rng.uniform(0.01, 0.07)),
            lean=float(rng.uniform(0.0, 0.08)),
            gesture_amp=float(rng.uniform(0.6, 1.3)),
            gesture_rate=float(rng.uniform(0.5, 1.2)),
            nod_amp=float(rng.uniform(0.1, 0.22)),
            right_handed=bool(rng.random() < 0.85),
            listen_clasp=bool(rng.random() < 0.35),
        )


def _bump(phi, center, width):
    d = (phi - center + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (d / width) ** 2)


def base_pose(p: Person, n: int) -> np.ndarray:
    """Relaxed standing pose angles (n, 24, 3): legs slightly apart, arms hanging, elbows a little flexed."""
    e = np.zeros((n, NJ, 3))
    e[:, J["left_hip"], 2] = p.stance_width
    e[:, J["left_knee"], 0] = 0.04
    e[:, J["left_ankle"], 0] = -0.04
    e[:, J["left_ankle"], 2] = -p.stance_width
    e[:, J["spine1"], 0] = p.lean * 0.5
    e[:, J["spine2"], 0] = p.lean * 0.5
    e[:, J["neck"], 0] = -p.lean * 0.5
    e[:, J["left_shoulder"], 2] = -p.arm_hang
    e[:, J["left_elbow"], 1] = -p.elbow_rest
    mirror_left_to_right(e)
    return e


def gait_pose(p: Person, phi: np.ndarray, a_s: np.ndarray, a_l: np.ndarray) -> np.ndarray:
    """Walking / stepping pose angles (n, 24, 3) at gait phase ``phi`` (cycles; 0 = left heel strike, 0.5 = right),
    stride amplitude ``a_s`` (0 = no forward sweep) and lift amplitude ``a_l`` (0 = feet stay down), both (n,)."""
    phi = np.asarray(phi, np.float64)
    a_s = np.asarray(a_s, np.float64)[:, None]
    a_l = np.asarray(a_l, np.float64)[:, None]
    march = np.maximum(a_l - a_s, 0.0)
    ph = np.stack([phi % 1.0, (phi + 0.5) % 1.0], axis=1)  # (n, 2): left, right leg phase
    hip = -(a_s * p.stride * (0.09 + 0.36 * np.cos(2 * np.pi * ph) + 0.12 * _bump(ph, 0.8, 0.08))
            + march * 0.5 * _bump(ph, 0.72, 0.12))
    knee = (a_s * 0.22 * _bump(ph, 0.1, 0.07) + a_l * p.knee_lift * 1.1 * _bump(ph, 0.69, 0.11)
            + march * 0.2 * _bump(ph, 0.72, 0.12))
    ankle = a_s * (0.25 * _bump(ph, 0.58, 0.05) - 0.1 * _bump(ph, 0.38, 0.1)) - a_l * 0.15 * _bump(ph, 0.85, 0.07)
    e = base_pose(p, len(phi))
    for side, (hj, kj, aj) in enumerate((("left_hip", "left_knee", "left_ankle"),
                                          ("right_hip", "right_knee", "right_ankle"))):
        e[:, J[hj], 0] += hip[:, side]
        e[:, J[kj], 0] += knee[:, side]
        e[:, J[aj], 0] += ankle[:, side]
    c = np.cos(2 * np.pi * phi)
    s = a_s[:, 0]
    e[:, 0, 1] = -0.08 * s * c  # pelvis turns with the forward leg
    e[:, 0, 2] = 0.04 * s * np.sin(2 * np.pi * phi)  # drops on the swing side
    e[:, J["spine3"], 1] = 0.1 * s * c  # thorax counter-rotates
    e[:, J["spine1"], 0] += 0.05 * s  # walking lean
    # arms swing opposite to the legs: left arm forward when the right leg is forward (phi = 0.5)
    swing = 0.35 * p.arm_swing * s
    e[:, J["left_shoulder"], 0] = swing * c
    e[:, J["right_shoulder"], 0] = -swing * c
    e[:, J["left_elbow"], 1] -= 0.15 * s * p.arm_swing * (1 - c) / 2
    e[:, J["right_elbow"], 1] += 0.15 * s * p.arm_swing * (1 + c) / 2
    return e


def sit_angles(p: Person, hip_flex: float, knee: float, n: int) -> np.ndarray:
    """Seated pose angles (n, 24, 3): thighs forward, shanks down, feet flat, hands on the thighs."""
    e = base_pose(p, n)
    e[:, 0, 0] = -0.08  # pelvis rolled back a little
    e[:, J["spine1"], 0] += 0.1
    e[:, J["spine2"], 0] += 0.05
    for side in ("left", "right"):
        sign = 1.0 if side == "left" else -1.0
        e[:, J[side + "_hip"], 0] = -hip_flex + 0.08
        e[:, J[side + "_hip"], 2] = sign * 0.12
        e[:, J[side + "_knee"], 0] = knee
        e[:, J[side + "_ankle"], 0] = hip_flex - knee
        e[:, J[side + "_ankle"], 2] = -sign * 0.12
        e[:, J[side + "_shoulder"], 0] = -0.45
        e[:, J[side + "_shoulder"], 2] = -sign * 1.35
        e[:, J[side + "_elbow"], 1] = -sign * 0.95
    return e


class SeatSolver:
    """Seated hip / knee angles that put the feet flat on the floor with the pelvis ``offset`` above the seat."""

    PELVIS_ABOVE_SEAT = 0.055  # fraction of body height: pelvis joint above the seat surface

    def __init__(self, p: Person):
        self.p = p
        self.knees = np.linspace(0.8, 1.6, 17)  # feet forward of the knees up to shanks vertical: monotonic heights
        self.hips = np.array([1.25, 1.4, 1.55, 1.7])
        hh, kk = np.meshgrid(self.hips, self.knees, indexing="ij")
        e = np.concatenate([sit_angles(p, h, k, 1) for h, k in zip(hh.ravel(), kk.ravel(), strict=True)])
        joints, _ = fk_body(euler_mats(e), p.height)
        self.pelvis_h = (-lowest_sole(joints, p.height)).reshape(hh.shape)  # (hips, knees)

    def solve(self, seat_height: float) -> tuple[float, float]:
        """(hip flexion, knee flexion) in radians for a seat surface ``seat_height`` above the floor."""
        target = seat_height + self.PELVIS_ABOVE_SEAT * self.p.height
        best, best_cost = None, np.inf
        for i, h in enumerate(self.hips):
            ph = self.pelvis_h[i]
            k = float(np.interp(target, ph, self.knees))
            miss = max(ph[0] - target, target - ph[-1], 0.0)
            cost = 10.0 * miss + abs(k - 1.45) + 0.5 * abs(h - 1.5)
            if cost < best_cost:
                best, best_cost = (float(h), k), cost
        return best

    def pelvis_height(self, seat_height: float) -> float:
        return seat_height + self.PELVIS_ABOVE_SEAT * self.p.height


def lowest_sole(joints: np.ndarray, height: float) -> np.ndarray:
    """Height (T,) of the lowest sole point (heels under the ankles, balls of the feet) relative to the pelvis."""
    return sole_heights(joints, height).min(axis=-1)


def sole_heights(joints: np.ndarray, height: float) -> np.ndarray:
    """(T, 2) lowest sole point of the left and right foot (heel = ankle - sole depth, ball = foot joint - its rest
    height), z relative to the joints' frame."""
    ankle_drop = float(sk.sole_below_ankle(height))
    ball_drop = float(sk.REST_JOINT_FRACTIONS[LEFT_FOOT, 1] - sk.REST_JOINT_FRACTIONS[LEFT_ANKLE, 1]) * height
    heel = joints[:, [LEFT_ANKLE, RIGHT_ANKLE], 2] - ankle_drop
    ball = joints[:, [LEFT_FOOT, RIGHT_FOOT], 2] - ankle_drop - ball_drop
    return np.minimum(heel, ball)


def rotz2(psi) -> np.ndarray:
    """(..., 2, 2) planar rotations."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def support_points(joints: np.ndarray) -> np.ndarray:
    """(T, 3, 2) horizontal support points in the body frame: left ankle, right ankle, their mean."""
    a = joints[:, [LEFT_ANKLE, RIGHT_ANKLE], :2]
    return np.concatenate([a, a.mean(axis=1, keepdims=True)], axis=1)


def integrate_root(sup: np.ndarray, psi: np.ndarray, support: np.ndarray, xy0: np.ndarray,
                   prev: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Root positions (T, 2) that keep the support point of every frame fixed on the floor.

    sup (T, 3, 2) body-frame support points, psi (T,) headings, support (T,) in {0, 1, 2}. Frame 0's root is ``xy0``
    when ``prev`` is None; else ``prev = (sup of the previous frame (3, 2), its psi)`` and ``xy0`` is that frame's root,
    so the first frame continues from it.
    """
    t = len(psi)
    if prev is not None:
        sup = np.concatenate([prev[0][None], sup])
        psi = np.concatenate([[prev[1]], psi])
        support = np.concatenate([support[:1], support])
    idx = np.arange(len(psi))
    rz = rotz2(psi)
    cur = np.einsum("tij,tj->ti", rz[1:], sup[idx[1:], support[1:]])
    old = np.einsum("tij,tj->ti", rz[:-1], sup[idx[:-1], support[1:]])
    steps = np.concatenate([np.zeros((1, 2)), -(cur - old)])
    xy = xy0 + np.cumsum(steps, axis=0)
    return xy[1:] if prev is not None else xy[:t]


# ---- gait table for the walking controller ------------------------------------------------------------------------


class GaitTable:
    """Body-frame ankle positions over (phase, amplitude) for the walking controller, and the stride per cycle."""

    N_PHI, N_AMP = 48, 6

    def __init__(self, p: Person, scale: float = 1.0):
        """Table for stride amplitude ``a_s = scale * amp`` and lift ``a_l = amp``, amp in [0, 1]."""
        self.scale = scale
        phi = np.repeat(np.arange(self.N_PHI) / self.N_PHI, self.N_AMP)
        amp = np.tile(np.linspace(0.0, 1.0, self.N_AMP), self.N_PHI)
        joints, _ = fk_body(euler_mats(gait_pose(p, phi, scale * amp, amp)), p.height)
        self.sup = support_points(joints).reshape(self.N_PHI, self.N_AMP, 3, 2)
        self.sole = sole_heights(joints, p.height).reshape(self.N_PHI, self.N_AMP, 2)
        self.stride = self._advance(np.zeros(40), np.ones(40)) / 1.0  # metres per cycle at full amplitude

    def _advance(self, phi0: np.ndarray, amps: np.ndarray, cycles: float = 1.0) -> float:
        """Forward distance of the pinned-foot integration over ``cycles`` gait cycles with per-step amplitudes."""
        k = len(amps)
        x = 0.0
        phi, amp = float(phi0[0]), float(amps[0])
        old, sole = self.lookup(phi, amp)
        sup = choose_support(SUPPORT_BOTH, sole[0], sole[1], phi)
        for i in range(1, k + 1):
            phi += cycles / k
            amp = float(amps[min(i, k - 1)])
            new, sole = self.lookup(phi, amp)
            sup = SUPPORT_BOTH if amp <= 0.02 else choose_support(sup, sole[0], sole[1], phi)
            x -= new[sup, 0] - old[sup, 0]
            old = new
        return x

    def stop_distance(self, ramp_cycles: float, steps: int = 24) -> float:
        """Mean distance walked while the amplitude ramps linearly from 1 to 0 over ``ramp_cycles`` gait cycles."""
        amps = np.linspace(1.0, 0.0, steps)
        return float(np.mean([self._advance(np.full(1, p0), amps, ramp_cycles) for p0 in np.arange(8) / 8]))

    def lookup(self, phi: float, amp: float) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear lookup: support points (3, 2) and sole heights (2,) at (phi, amp)."""
        x = (phi % 1.0) * self.N_PHI
        i0 = int(x) % self.N_PHI
        i1 = (i0 + 1) % self.N_PHI
        wx = x - int(x)
        y = min(max(amp, 0.0), 1.0) * (self.N_AMP - 1)
        j0 = min(int(y), self.N_AMP - 2)
        wy = y - j0
        out = []
        for s in (self.sup, self.sole):
            out.append((1 - wx) * ((1 - wy) * s[i0, j0] + wy * s[i0, j0 + 1])
                       + wx * ((1 - wy) * s[i1, j0] + wy * s[i1, j0 + 1]))
        return out[0], out[1]


SUPPORT_AUTO = -1
SWITCH_HYSTERESIS_M = 0.002
# gait phases in which each foot may carry the body (left heel strike at 0, right at 0.5); they overlap in the
# double-support phases, where the lower foot is chosen
_STANCE_WINDOW = (0.0, 0.65)


def in_stance_window(phi: float, foot: int) -> bool:
    u = (phi - 0.5 * foot) % 1.0
    return _STANCE_WINDOW[0] <= u < _STANCE_WINDOW[1]


def choose_support(prev: int, sole_left: float, sole_right: float, phi: float) -> int:
    """The foot pinned to the floor: one inside its stance window; in double support the lower one, switching only
    when the other sole is lower by more than a small hysteresis."""
    cand = [f for f in (SUPPORT_LEFT, SUPPORT_RIGHT) if in_stance_window(phi, f)]
    if len(cand) == 1:
        return cand[0]
    soles = (sole_left, sole_right)
    lo = int(sole_right < sole_left)
    if prev in (SUPPORT_LEFT, SUPPORT_RIGHT) and soles[1 - prev] > soles[prev] - SWITCH_HYSTERESIS_M:
        return prev
    return lo


def resolve_support(sole: np.ndarray, phi: np.ndarray, support: np.ndarray, start: int = SUPPORT_BOTH) -> np.ndarray:
    """Resolve the ``SUPPORT_AUTO`` frames of ``support`` (T,) with ``choose_support`` (sole (T, 2), phase (T,))."""
    out = np.array(support)
    prev = start
    for t in range(len(out)):
        if out[t] == SUPPORT_AUTO:
            out[t] = choose_support(prev, float(sole[t, 0]), float(sole[t, 1]), float(phi[t]))
        prev = int(out[t])
    return out


# ---- gaze, gestures, nods -----------------------------------------------------------------------------------------


def smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 with edge padding."""
    if sigma_frames <= 0:
        return x
    r = int(3 * sigma_frames) + 1
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_frames) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)], 0)
    flat = pad.reshape(len(pad), -1)
    out = np.stack([np.convolve(flat[:, i], k, mode="valid") for i in range(flat.shape[1])], -1)
    return out.reshape(x.shape)


def smooth_noise(rng: np.random.Generator, n: int, dims: int, rate_hz: float, fps: float) -> np.ndarray:
    """Band-limited noise (n, dims) in about [-1, 1] with a dominant frequency near ``rate_hz``."""
    t = np.arange(n) / fps
    out = np.zeros((n, dims))
    for k in range(3):
        f = rate_hz * rng.uniform(0.6, 1.6, size=dims) * (1 + k)
        phase = rng.uniform(0, 2 * np.pi, dims)
        out += rng.uniform(0.5, 1.0, size=dims) / (1 + k) * np.sin(2 * np.pi * f * t[:, None] + phase)
    return out / 1.6


def gaze_angles(head_xyz: np.ndarray, psi: np.ndarray, target: np.ndarray, yaw_limit: float = 1.2,
                pitch_limit: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Head yaw (left +) and pitch (down +) relative to the body heading that look from ``head_xyz`` (T, 3) at
    ``target`` (T, 3), clipped to the limits."""
    d = target - head_xyz
    fwd = np.stack([np.cos(psi), np.sin(psi)], -1)
    left = np.stack([-np.sin(psi), np.cos(psi)], -1)
    yaw = np.arctan2((d[:, :2] * left).sum(-1), (d[:, :2] * fwd).sum(-1))
    pitch = -np.arctan2(d[:, 2], np.linalg.norm(d[:, :2], axis=-1))
    return np.clip(yaw, -yaw_limit, yaw_limit), np.clip(pitch, -pitch_limit, pitch_limit)


def apply_gaze(e: np.ndarray, yaw: np.ndarray, pitch: np.ndarray) -> None:
    """In place: distribute a head yaw / pitch over neck and head (the thorax, and so the arms, stay put)."""
    e[:, J["neck"], 1] += 0.4 * yaw
    e[:, HEAD, 1] += 0.6 * yaw
    e[:, J["neck"], 0] += 0.4 * pitch
    e[:, HEAD, 0] += 0.6 * pitch


def gesture_pose(p: Person, rng: np.random.Generator, n: int, fps: float, weight: np.ndarray) -> np.ndarray:
    """Arm angle offsets (n, 24, 3) of a talker's co-speech gestures, scaled per frame by ``weight`` (n,)."""
    e = np.zeros((n, NJ, 3))
    noise = smooth_noise(rng, n, 8, p.gesture_rate, fps)
    amp = p.gesture_amp * weight
    dom, other = ("right", "left") if p.right_handed else ("left", "right")
    for side, gain in ((dom, 1.0), (other, float(rng.uniform(0.2, 0.8)))):
        k = 0 if side == dom else 4
        sign = 1.0 if side == "left" else -1.0
        g = amp * gain
        e[:, J[side + "_shoulder"], 0] = g * (-0.45 - 0.3 * noise[:, k])  # forward
        e[:, J[side + "_shoulder"], 2] = sign * g * (0.3 + 0.2 * noise[:, k + 1])  # out / up from hanging
        e[:, J[side + "_shoulder"], 1] = sign * g * (-0.2 + 0.15 * noise[:, k + 2])
        e[:, J[side + "_elbow"], 1] = -sign * g * (0.9 + 0.45 * noise[:, k + 3])
        e[:, J[side + "_wrist"], 0] = g * 0.3 * noise[:, k + 2]
    e[:, HEAD, 1] += 0.08 * weight * noise[:, 5]
    e[:, HEAD, 0] += 0.06 * weight * noise[:, 6]
    return e


def listen_pose(p: Person, weight: np.ndarray) -> np.ndarray:
    """Arm angle offsets (n, 24, 3) of a listener who holds the hands together in front (``p.listen_clasp``)."""
    e = np.zeros((len(weight), NJ, 3))
    if not p.listen_clasp:
        return e
    for side, sign in (("left", 1.0), ("right", -1.0)):
        e[:, J[side + "_shoulder"], 0] = -0.3 * weight
        e[:, J[side + "_shoulder"], 2] = -sign * 0.1 * weight
        e[:, J[side + "_shoulder"], 1] = -sign * 0.35 * weight
        e[:, J[side + "_elbow"], 1] = -sign * (1.35 - p.elbow_rest) * weight
    return e


def nod_signal(rng: np.random.Generator, listening: np.ndarray, fps: float, amp: float) -> np.ndarray:
    """Head pitch offsets (n,) of nod bursts (about 1-2 per 3 s of listening)."""
    n = len(listening)
    out = np.zeros(n)
    t = 0
    while t < n:
        t += int(rng.uniform(0.8, 2.5) * fps)
        if t >= n:
            break
        if not listening[t]:
            continue
        dur = int(rng.uniform(0.6, 1.3) * fps)
        f = rng.uniform(1.5, 2.5)
        k = np.arange(min(dur, n - t))
        env = np.sin(np.pi * k / max(dur, 1)) ** 2
        out[t:t + len(k)] += amp * env * np.maximum(np.sin(2 * np.pi * f * k / fps), -0.3)
        t += dur
    return out * listening


# ---- two-bone arm IK ----------------------------------------------------------------------------------------------


def arm_ik(joints: np.ndarray, rots: np.ndarray, target: np.ndarray, side: str, height: float,
           pole: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local shoulder and elbow rotations (T, 3, 3) that put the ``side`` wrist at ``target`` (T, 3).

    ``joints``/``rots`` come from FK of the same frames (any frame of reference; only the shoulder position and the
    collar's global rotation are used), ``pole`` (T, 3) is the direction the elbow should point to. Targets out of
    reach are pulled in to 99 % of the arm's length. Returns (shoulder local, elbow local, reached wrist position).
    """
    sj, ej, wj, cj = (J[f"{side}_{n}"] for n in ("shoulder", "elbow", "wrist", "collar"))
    rest = sk.rest_joints(height)
    u1 = rest[ej] - rest[sj]
    u2 = rest[wj] - rest[ej]
    l1, l2 = np.linalg.norm(u1), np.linalg.norm(u2)
    s = joints[:, sj]
    d = target - s
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    reach = 0.99 * (l1 + l2)
    d = d * np.minimum(1.0, reach / np.maximum(dist, 1e-9))
    dist = np.minimum(dist, reach)
    dn = d / np.maximum(dist, 1e-9)
    # elbow on the circle, on the pole side of the shoulder-target axis
    cos_a = np.clip((l1**2 + dist**2 - l2**2) / (2 * l1 * np.maximum(dist, 1e-9)), -1.0, 1.0)
    pole_perp = pole - (pole * dn).sum(-1, keepdims=True) * dn
    pole_perp /= np.maximum(np.linalg.norm(pole_perp, axis=-1, keepdims=True), 1e-9)
    elbow = s + l1 * (cos_a * dn + np.sqrt(1 - cos_a**2) * pole_perp)
    d1 = (elbow - s) / l1
    d2 = s + d - elbow
    d2 /= np.maximum(np.linalg.norm(d2, axis=-1, keepdims=True), 1e-9)
    # shoulder global rotation: maps the canonical upper-arm axis x_loc onto d1 and the elbow flexion axis (canonical
    # y) onto the normal of the arm plane. Anatomical flexion (left elbow y < 0, right elbow y > 0) bends the forearm
    # towards canonical +z for both arms, so canonical +z must map onto the bend direction.
    x_loc = u1 / l1
    y_loc = np.array([0.0, 1.0, 0.0])
    y_loc = y_loc - (y_loc @ x_loc) * x_loc
    y_loc /= np.linalg.norm(y_loc)
    z_loc = np.cross(x_loc, y_loc)  # +z for the left arm (x_loc ~ +x), -z for the right arm (x_loc ~ -x)
    bend = d2 - (d2 * d1).sum(-1, keepdims=True) * d1
    nb = np.linalg.norm(bend, axis=-1, keepdims=True)
    fallback = -pole_perp  # straight arm: bend away from the elbow side
    bend = np.where(nb > 1e-6, bend / np.maximum(nb, 1e-9), fallback)
    x_w = d1
    z_w = bend * np.sign(z_loc[2])
    y_w = np.cross(z_w, x_w)
    world = np.stack([x_w, y_w, z_w], -1)  # columns
    local_basis = np.stack([x_loc, y_loc, z_loc], -1)
    g_sh = world @ local_basis.T
    shoulder_local = np.swapaxes(rots[:, cj], -1, -2) @ g_sh
    # elbow: rotation about the shoulder-local y axis taking the rest forearm onto the target forearm direction
    f_loc = np.einsum("tji,tj->ti", g_sh, d2)
    u2n = u2 / l2
    ang_target = np.arctan2(f_loc[:, 0], f_loc[:, 2])  # angle about y measured from +z towards +x
    ang_rest = np.arctan2(u2n[0], u2n[2])
    theta = ang_target - ang_rest
    theta = (theta + np.pi) % (2 * np.pi) - np.pi
    elbow_local = rot.np_aa_to_mat(np.stack([np.zeros_like(theta), theta, np.zeros_like(theta)], -1))
    return shoulder_local, elbow_local, s + d
