"""BVH motion capture -> SMPL-24 on the built-in skeleton (retargeting by inverse kinematics), and two-person pairs.

Pipeline for one BVH file:

0. Skeleton family, recognised by joint names (``FAMILIES``, ``detect_family``): SMPL names, CMU cgspeed (Hips,
   LeftUpLeg, ..., Spine1, Neck1), Bandai (joint_Root > Hips > Spine > Chest > Neck > Head, UpperLeg_L, ...), Blender
   / Rigify as in ReActIdle (pelvis, spine, spine.001, neck, face, thigh.L, ...; wrists and toes from end sites) and
   the Daz-style CMU conversion (hip, abdomen, chest, lThigh, lShin, lShldr, ...). A file that fits none is rejected
   with the joints the closest family lacks. The family gives the maps from SMPL joints to BVH joints (position
   targets and rotations).
1. ``read_bvh``: hierarchy (joints, end sites, offsets, channels) and the motion table. Rotation channels compose in
   the order they are listed (``Zrotation Yrotation Xrotation``: R = Rz Ry Rx, degrees); position channels, on any
   joint (Bandai: all of them), replace the joint's offset; a child's position is its parent's position plus the
   parent's global rotation times its offset.
2. ``Bvh.forward``: global joint positions and rotations per frame, in the file's frame and units.
3. Rest reference and size (``bvh_to_world``): a calibration T-pose frame (CMU: frame 0; ``detect_tpose_frame``) is
   dropped from the motion and used as the rest reference; without one, the hierarchy's rest pose (all rotations
   zero, from the offsets) when it is SMPL's T-pose, else the joint orientations are aligned segment by segment on
   an upright rest pose or on the most upright motion frame (Bandai, whose bones run along local x). Body height:
   head top to sole in the rest pose when the family marks the head top (CMU, SMPL, Daz), else fitted to the bone
   lengths. Units (``infer_scale``): the one of m, cm, mm, inch, CMU (0.0254 / 0.45 m) that makes that height a
   person's; ``scale`` overrides.
4. World frame: BVH is y up; REP 103 is z up: ``(x, y, z) -> (x, -z, y)``, times the scale.
5. Resampling to ``fps`` (30): joint positions linearly, rotations by SLERP.
6. Retargeting (``retarget``): every SMPL joint takes the orientation of its BVH counterpart relative to the rest
   reference (``G_smpl = M R_bvh(t) R_ref^T``, which is exact when the reference matches SMPL's rest T-pose) as the
   initial guess; then the joint rotations and the root translation are fitted to the BVH joint positions with
   L-BFGS on ``body.fk.BuiltinSkeleton``, with a weak pull towards the initial rotations (it fixes bone twist, which
   positions do not determine, and the head orientation, which the headset pose depends on) and a temporal
   smoothness term. The residual (mm, per joint and overall) is reported: the built-in skeleton has fixed
   proportions, so a BVH skeleton with other proportions cannot be matched exactly.

``load_bvh_pair`` turns two BVH files that share one world frame (a two-person capture) into an evaluation episode:
both bodies on a common floor at z = 0, the wearer's headset pose from the wearer's fitted head joint
(``body.frames.headset_pose_from_head``) and a flat-floor scene cloud. Whole datasets are converted once into a cache
by ``data.motion_cache`` (``seeme-convert bvh-dir``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from seeme_ros.body import frames
from seeme_ros.body.fk import BuiltinSkeleton
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import aa_to_mat, mat_to_aa, slerp_resample
from seeme_ros.body.skeleton import (
    HEAD,
    JOINT_NAMES,
    NUM_JOINTS,
    PARENTS,
    betas_for_height,
)

_AXES = {"X": 0, "Y": 1, "Z": 2}


class BvhError(ValueError):
    """The BVH text is malformed or lacks what the importer needs."""


CMU_SCALE = 0.0254 / 0.45  # metres per CMU BVH unit (data README)
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # (x, y, z) -> (x, -z, y)
# Length units a BVH may be written in (metres per file unit); ``infer_scale`` picks one from the body's height.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": CMU_SCALE}
PLAUSIBLE_HEIGHT_M = (1.0, 2.3)  # a standing adult (or teenager); outside this the units are judged wrong

# SMPL joint -> BVH joint whose position is the target and whose global rotation gives the initial orientation.
# Positions: None = no position target (the joint is placed by its parents). Rotations: the BVH joint whose global
# frame moves like the SMPL joint's (the segment from the joint to its child).
CMU_POSITION_MAP: dict[str, str | None] = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "Spine",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": None, "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine1", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck1", "left_collar": None, "right_collar": None, "head": "Head", "left_shoulder": "LeftArm",
    "right_shoulder": "RightArm", "left_elbow": "LeftForeArm", "right_elbow": "RightForeArm",
    "left_wrist": "LeftHand", "right_wrist": "RightHand", "left_hand": "LeftHandIndex1",
    "right_hand": "RightHandIndex1",
}  # fmt: skip
CMU_ROTATION_MAP: dict[str, str] = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "LowerBack",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine", "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine1", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck1", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand", "left_hand": "LeftHand",
    "right_hand": "RightHand",
}  # fmt: skip
SMPL_IDENTITY_MAP: dict[str, str] = {n: n for n in JOINT_NAMES}  # a BVH of an SMPL-topology skeleton


def _sided(table: dict[str, tuple], left: str, right: str) -> dict[str, tuple]:
    """Expand ``{"left_x": ("Foo{s}",)}`` into left and right entries, ``{s}`` becoming ``left`` / ``right``."""
    out: dict[str, tuple] = {}
    for smpl, cands in table.items():
        if smpl.startswith("left_"):
            out[smpl] = tuple(c.format(s=left) for c in cands)
            out["right_" + smpl[5:]] = tuple(c.format(s=right) for c in cands)
        else:
            out[smpl] = tuple(cands)
    return out


@dataclass(frozen=True)
class SkeletonFamily:
    """A naming convention of BVH skeletons: per SMPL joint, candidate BVH joints (the first present one is used) for
    the position target (empty: no target) and for the rotation (required). ``head_top``: end sites that mark the
    top of the head (then the body height is measured in the rest pose; otherwise it is fitted to the bone lengths,
    see ``rest_height``)."""

    name: str
    positions: dict[str, tuple[str, ...]]
    rotations: dict[str, tuple[str, ...]]
    head_top: tuple[str, ...] = ()
    feet: tuple[str, ...] = ()

    def missing(self, names) -> list[str]:
        """BVH joints this family needs that ``names`` lacks (the first candidate of each unresolved entry)."""
        have = set(names)
        need = [c for c in list(self.rotations.values()) + [p for p in self.positions.values() if p]
                if not any(n in have for n in c)]  # fmt: skip
        return sorted({c[0] for c in need})

    def maps(self, names) -> tuple[dict[str, str | None], dict[str, str]]:
        """(position map, rotation map), SMPL joint -> BVH joint name, for a BVH with joints ``names``."""
        missing = self.missing(names)
        if missing:
            raise BvhError(f"{self.name} skeleton lacks joints {missing}")
        have = set(names)

        def first(c):
            return next((n for n in c if n in have), None)

        return ({j: first(self.positions.get(j, ())) for j in JOINT_NAMES},
                {j: first(self.rotations[j]) for j in JOINT_NAMES})  # fmt: skip


def _one(m: dict[str, str | None]) -> dict[str, tuple[str, ...]]:
    return {k: (v,) if v else () for k, v in m.items()}


FAMILIES: tuple[SkeletonFamily, ...] = (
    SkeletonFamily("smpl", _one(SMPL_IDENTITY_MAP), _one(SMPL_IDENTITY_MAP), ("head_End",),
                   ("left_foot_End", "right_foot_End", "left_foot", "right_foot", "left_ankle", "right_ankle")),
    SkeletonFamily("cmu", _one(CMU_POSITION_MAP), _one(CMU_ROTATION_MAP), ("Head_End",),
                   ("LeftToeBase_End", "RightToeBase_End", "LeftToeBase", "RightToeBase", "LeftFoot", "RightFoot")),
    # Bandai-Namco-Research-Motiondataset: joint_Root > Hips > Spine > Chest > Neck > Head, *_L / *_R limbs; every
    # joint has position channels; bones run along local x, so the zero-rotation rest pose is not a standing pose.
    SkeletonFamily("bandai", _sided({
        "pelvis": ("Hips",), "left_hip": ("UpperLeg{s}",), "left_knee": ("LowerLeg{s}",), "left_ankle": ("Foot{s}",),
        "left_foot": ("Toes{s}",), "spine1": ("Spine",), "spine3": ("Chest",), "neck": ("Neck",), "head": ("Head",),
        "left_collar": ("Shoulder{s}",), "left_shoulder": ("UpperArm{s}",), "left_elbow": ("LowerArm{s}",),
        "left_wrist": ("Hand{s}",),
    }, "_L", "_R"), _sided({
        "pelvis": ("Hips",), "left_hip": ("UpperLeg{s}",), "left_knee": ("LowerLeg{s}",), "left_ankle": ("Foot{s}",),
        "left_foot": ("Toes{s}",), "spine1": ("Spine",), "spine2": ("Spine",), "spine3": ("Chest",),
        "neck": ("Neck",), "head": ("Head",), "left_collar": ("Shoulder{s}",), "left_shoulder": ("UpperArm{s}",),
        "left_elbow": ("LowerArm{s}",), "left_wrist": ("Hand{s}",), "left_hand": ("Hand{s}",),
    }, "_L", "_R")),  # fmt: skip
    # Blender / Rigify deform bones (ReActIdle): pelvis, spine, spine.001, neck, face, *.L / *.R; no hands (the
    # forearm's end site is the wrist) and no toes (the foot's end site is the toe tip).
    SkeletonFamily("rigify", _sided({
        "pelvis": ("pelvis",), "left_hip": ("thigh{s}",), "left_knee": ("shin{s}",), "left_ankle": ("foot{s}",),
        "left_foot": ("toe{s}", "foot{s}_End"), "spine2": ("spine.001",), "neck": ("neck",),
        "head": ("head", "face"), "left_shoulder": ("upper_arm{s}",), "left_elbow": ("forearm{s}",),
        "left_wrist": ("hand{s}", "forearm{s}_End"),
    }, ".L", ".R"), _sided({
        "pelvis": ("pelvis",), "left_hip": ("thigh{s}",), "left_knee": ("shin{s}",), "left_ankle": ("foot{s}",),
        "left_foot": ("toe{s}", "foot{s}"), "spine1": ("spine",), "spine2": ("spine",), "spine3": ("spine.001",),
        "neck": ("neck",), "head": ("head", "face"), "left_collar": ("shoulder{s}",),
        "left_shoulder": ("upper_arm{s}",), "left_elbow": ("forearm{s}",), "left_wrist": ("hand{s}", "forearm{s}"),
        "left_hand": ("hand{s}", "forearm{s}"),
    }, ".L", ".R")),  # fmt: skip
    # Daz-friendly CMU conversion (cgspeed "Daz" release): hip > abdomen > chest > neck > head, lCollar / lShldr /
    # lForeArm / lHand, lButtock > lThigh > lShin > lFoot (the foot's end site is the toe).
    SkeletonFamily("daz", _sided({
        "pelvis": ("hip",), "left_hip": ("{s}Thigh",), "left_knee": ("{s}Shin",), "left_ankle": ("{s}Foot",),
        "left_foot": ("{s}Toe", "{s}Foot_End"), "spine1": ("abdomen",), "spine3": ("chest",), "neck": ("neck",),
        "head": ("head",), "left_shoulder": ("{s}Shldr",), "left_elbow": ("{s}ForeArm",), "left_wrist": ("{s}Hand",),
        "left_hand": ("{s}Mid1", "{s}Index1"),
    }, "l", "r"), _sided({
        "pelvis": ("hip",), "left_hip": ("{s}Thigh",), "left_knee": ("{s}Shin",), "left_ankle": ("{s}Foot",),
        "left_foot": ("{s}Toe", "{s}Foot"), "spine1": ("abdomen",), "spine2": ("abdomen",), "spine3": ("chest",),
        "neck": ("neck",), "head": ("head",), "left_collar": ("{s}Collar",), "left_shoulder": ("{s}Shldr",),
        "left_elbow": ("{s}ForeArm",), "left_wrist": ("{s}Hand",), "left_hand": ("{s}Hand",),
    }, "l", "r"), ("head_End",),
                   ("lToe_End", "rToe_End", "lFoot_End", "rFoot_End", "lToe", "rToe", "lFoot", "rFoot")),  # fmt: skip
)
FAMILY_BY_NAME = {f.name: f for f in FAMILIES}


def detect_family(names, source: str = "") -> SkeletonFamily:
    """The skeleton family whose joints ``names`` has (in ``FAMILIES`` order); otherwise a ``BvhError`` naming the
    closest family and the joints it lacks."""
    names = list(names)
    scored = [(len(f.missing(names)), i, f) for i, f in enumerate(FAMILIES)]
    n_missing, _, best = min(scored, key=lambda s: s[:2])
    if n_missing == 0:
        return best
    raise BvhError(f"{source or 'BVH'}: skeleton not recognised (known: {', '.join(f.name for f in FAMILIES)}); the "
                   f"closest, {best.name}, lacks joints {best.missing(names)}")  # fmt: skip


def infer_scale(height_units: float, units: str | float | None = None, source: str = "") -> tuple[float, str]:
    """(metres per file unit, unit name) for a body ``height_units`` tall in file units.

    units: None / "auto" picks the unit of ``UNITS`` that makes the body closest to 1.7 m (log scale) and fails
    unless that lies in ``PLAUSIBLE_HEIGHT_M``; a unit name or a number (metres per unit) overrides.
    """
    if units is not None and units != "auto":
        if isinstance(units, str):
            if units not in UNITS:
                raise BvhError(f"unknown units {units!r} (choose from {', '.join(UNITS)} or a number)")
            return UNITS[units], units
        return float(units), f"{float(units):g} m/unit"
    if not height_units > 0:
        raise BvhError(f"{source or 'BVH'}: body height {height_units} file units: cannot infer the units")
    name = min(UNITS, key=lambda u: abs(math.log(height_units * UNITS[u] / 1.7)))
    h = height_units * UNITS[name]
    if not PLAUSIBLE_HEIGHT_M[0] <= h <= PLAUSIBLE_HEIGHT_M[1]:
        raise BvhError(f"{source or 'BVH'}: body {height_units:.4g} file units tall is not a person in any of "
                       f"{', '.join(UNITS)}; pass the units explicitly")  # fmt: skip
    return UNITS[name], name


@dataclass
class Bvh:
    """A parsed BVH file. Joint arrays are in hierarchy order; end sites are joints named ``<parent>_End`` with no
    channels. ``motion`` is (T, C) with the channels in file order."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3) file units
    channels: list[list[str]]  # per joint, e.g. ["Xposition", ..., "Zrotation", ...]
    frame_time: float  # seconds
    motion: np.ndarray  # (T, C)
    source: str = ""

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise BvhError(f"{self.source or 'BVH'}: no joint named {name!r}") from None

    def forward(self, motion: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Global positions (T, J, 3) in file units and global rotations (T, J, 3, 3), in the file's frame."""
        m = self.motion if motion is None else np.asarray(motion, np.float64)
        t = m.shape[0]
        nj = len(self.names)
        pos = np.zeros((t, nj, 3))
        rot = np.zeros((t, nj, 3, 3))
        col = 0
        for j in range(nj):
            local_pos = np.broadcast_to(self.offsets[j], (t, 3)).copy()
            local_rot = np.broadcast_to(np.eye(3), (t, 3, 3)).copy()
            for ch in self.channels[j]:
                axis, kind = _AXES[ch[0].upper()], ch[1:].lower()
                v = m[:, col]
                col += 1
                if kind == "position":
                    local_pos[:, axis] = v
                else:
                    local_rot = local_rot @ _axis_rotation(axis, np.radians(v))
            p = self.parents[j]
            if p < 0:
                pos[:, j], rot[:, j] = local_pos, local_rot
            else:
                pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", rot[:, p], local_pos)
                rot[:, j] = rot[:, p] @ local_rot
        return pos, rot

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions of the hierarchy's rest pose (all rotations zero, root at its offset)."""
        pos = np.zeros((len(self.names), 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def parse_bvh(text: str, source: str = "") -> Bvh:
    """Parse BVH text (any line endings)."""
    where = source or "BVH"
    tokens_by_line = [ln.split() for ln in text.replace("\r\n", "\n").replace("\r", "\n").split("\n")]
    lines = [t for t in tokens_by_line if t]
    if not lines or lines[0][0].upper() != "HIERARCHY":
        raise BvhError(f"{where}: does not start with HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    last = -1
    i = 1
    while i < len(lines) and lines[i][0].upper() != "MOTION":
        tok = lines[i]
        key = tok[0].upper()
        if key in ("ROOT", "JOINT"):
            if len(tok) < 2:
                raise BvhError(f"{where}: {tok[0]} without a name")
            if key == "ROOT" and stack:
                raise BvhError(f"{where}: ROOT inside another joint")
            names.append(tok[1])
            parents.append(stack[-1] if stack else -1)
            offsets.append([])
            channels.append([])
            last = len(names) - 1
        elif key == "END":
            if not stack:
                raise BvhError(f"{where}: End Site outside a joint")
            names.append(f"{names[stack[-1]]}_End")
            parents.append(stack[-1])
            offsets.append([])
            channels.append([])
            last = len(names) - 1
        elif key == "{":
            if last < 0:
                raise BvhError(f"{where}: '{{' before any joint")
            stack.append(last)
        elif key == "}":
            if not stack:
                raise BvhError(f"{where}: unbalanced '}}'")
            stack.pop()
        elif key == "OFFSET":
            try:
                offsets[last] = [float(x) for x in tok[1:4]]
            except (ValueError, IndexError):
                raise BvhError(f"{where}: bad OFFSET line {' '.join(tok)!r}") from None
            if len(offsets[last]) != 3:
                raise BvhError(f"{where}: OFFSET needs 3 numbers: {' '.join(tok)!r}")
        elif key == "CHANNELS":
            n = int(tok[1])
            ch = tok[2 : 2 + n]
            if len(ch) != n or any(c[:1].upper() not in _AXES or c[1:].lower() not in ("position", "rotation")
                                   for c in ch):  # fmt: skip
                raise BvhError(f"{where}: bad CHANNELS line {' '.join(tok)!r}")
            channels[last] = ch
        else:
            raise BvhError(f"{where}: unexpected line {' '.join(tok)!r} in HIERARCHY")
        i += 1
    if stack:
        raise BvhError(f"{where}: hierarchy not closed")
    if not names or parents[0] != -1:
        raise BvhError(f"{where}: no ROOT joint")
    if any(len(o) != 3 for o in offsets):
        raise BvhError(f"{where}: a joint has no OFFSET")
    if i >= len(lines):
        raise BvhError(f"{where}: no MOTION section")
    try:
        n_frames = int(lines[i + 1][-1])
        frame_time = float(lines[i + 2][-1])
    except (IndexError, ValueError):
        raise BvhError(f"{where}: MOTION needs 'Frames: N' and 'Frame Time: dt'") from None
    if frame_time <= 0:
        raise BvhError(f"{where}: Frame Time must be > 0, got {frame_time}")
    n_ch = sum(len(c) for c in channels)
    rows = lines[i + 3 :]
    if len(rows) != n_frames:
        raise BvhError(f"{where}: 'Frames: {n_frames}' but {len(rows)} motion lines")
    try:
        motion = np.array([[float(x) for x in r] for r in rows], np.float64).reshape(n_frames, -1 if n_frames else n_ch)
    except ValueError:
        bad = next(k for k, r in enumerate(rows) if len(r) != n_ch or not _numeric(r))
        raise BvhError(f"{where}: motion line {bad} is not {n_ch} numbers") from None
    if motion.shape[1] != n_ch:
        raise BvhError(f"{where}: motion lines have {motion.shape[1]} values, the hierarchy has {n_ch} channels")
    if not np.all(np.isfinite(motion)):
        raise BvhError(f"{where}: motion has non-finite values")
    return Bvh(names, parents, np.asarray(offsets, np.float64), channels, frame_time, motion, source)


def _numeric(row) -> bool:
    try:
        [float(x) for x in row]
    except ValueError:
        return False
    return True


def read_bvh(path) -> Bvh:
    path = Path(path)
    return parse_bvh(path.read_text(encoding="utf-8", errors="strict"), str(path))


# ---- world frame, resampling -------------------------------------------------------------------------------------


def resample_times(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Output sample times (s) from 0 to the last input frame, at ``fps_out``."""
    duration = (num_frames - 1) / fps_in
    n = int(math.floor(duration * fps_out + 1e-6)) + 1
    return np.arange(n) / fps_out


def _resample_positions(pos: np.ndarray, t_in: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    flat = pos.reshape(pos.shape[0], -1)
    out = np.stack([np.interp(t_out, t_in, flat[:, k]) for k in range(flat.shape[1])], axis=-1)
    return out.reshape((t_out.shape[0],) + pos.shape[1:])


def _resample_rotations(rot: np.ndarray, t_in: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    rv = mat_to_aa(torch.from_numpy(rot)).numpy()
    return aa_to_mat(torch.from_numpy(slerp_resample(t_in, rv, t_out))).numpy()


@dataclass
class BvhMotion:
    """A BVH performance in the z-up world frame (metres), resampled: what retargeting fits to."""

    names: list[str]
    fps: float
    positions: np.ndarray  # (T, J, 3) world, metres
    rotations: np.ndarray  # (T, J, 3, 3) global joint rotations, world
    reference_rotations: np.ndarray  # (J, 3, 3) global rotations of the rest reference (T-pose), BVH frame
    rest_height_m: float  # standing height of the BVH body, head top to sole, metres
    source: str = ""
    # (24, 3, 3) per SMPL joint: R_ref such that the joint's initial SMPL global rotation is rotations[:, b] @ R_ref^T
    # for its rotation-map BVH joint b (None: reference_rotations[b], exact for a T-pose that matches SMPL's)
    smpl_reference: np.ndarray | None = None
    family: str = ""
    scale: float = 1.0  # metres per file unit
    units: str = ""
    reference: str = ""  # which pose served as the rest reference (see ``bvh_to_world``)
    height_source: str = ""  # "head top" (measured in the rest pose) or "bone lengths" (fitted)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise BvhError(f"{self.source or 'BVH'}: no joint named {name!r}") from None


def detect_tpose_frame(bvh: Bvh, zero_fraction: float = 0.8) -> int | None:
    """0 when frame 0 is a calibration T-pose (CMU cgspeed: at least ``zero_fraction`` of its rotation channels are
    exactly zero, and fewer than half of frame 1's), else None."""
    flat = [c for ch in bvh.channels for c in ch]
    cols = [k for k, c in enumerate(flat) if c.lower().endswith("rotation")]
    if bvh.num_frames < 3 or not cols:
        return None
    zero = np.abs(bvh.motion[:2, cols]) < 1e-9
    return 0 if zero[0].mean() >= zero_fraction and zero[1].mean() < 0.5 else None


# Per SMPL joint, for the reference orientation (``_aligned_reference``): candidate joint pairs (a, b) whose vector
# b - a is the segment axis, compared between the BVH reference pose and SMPL's rest pose ("up": the vertical), and
# the second axis: "hips" / "shoulders" (the body's left, from that joint pair) or "forward" (for sideways segments).
_SEGMENTS: dict[str, tuple[tuple, str]] = {
    "pelvis": ((("pelvis", "neck"), ("pelvis", "spine3"), ("pelvis", "head")), "hips"),
    "spine1": ((("spine1", "spine3"), ("spine1", "neck"), ("pelvis", "neck")), "hips"),
    "spine2": ((("spine2", "neck"), ("spine1", "neck"), ("pelvis", "neck")), "shoulders"),
    "spine3": ((("spine3", "neck"), ("spine2", "neck"), ("spine1", "neck"), ("pelvis", "neck")), "shoulders"),
    # neck and head: the BVH's neck-to-head bone is taken as vertical in SMPL's rest pose (within 6 deg in Bandai's
    # "normal" style at the reference frame), so a head bowed at the reference frame (elderly styles) stays bowed
    "neck": ((("neck", "head", "up"), "up"), "shoulders"),
    "head": ((("neck", "head", "up"), "up"), "shoulders"),
    "left_hip": ((("left_hip", "left_knee"),), "hips"),
    "left_knee": ((("left_knee", "left_ankle"),), "hips"),
    "left_ankle": ((("left_ankle", "left_foot"),), "hips"),
    "left_foot": ((("left_ankle", "left_foot"),), "hips"),
    "left_collar": ((("neck", "left_shoulder"), ("spine3", "left_shoulder")), "forward"),
    "left_shoulder": ((("left_shoulder", "left_elbow"),), "forward"),
    "left_elbow": ((("left_elbow", "left_wrist"),), "forward"),
    "left_wrist": ((("left_wrist", "left_hand"), ("left_elbow", "left_wrist")), "forward"),
    "left_hand": ((("left_wrist", "left_hand"), ("left_elbow", "left_wrist")), "forward"),
}
for _k in [k for k in _SEGMENTS if k.startswith("left_")]:
    _pairs, _second = _SEGMENTS[_k]
    _SEGMENTS["right_" + _k[5:]] = (tuple(p if p == "up" else tuple(n.replace("left_", "right_") for n in p)
                                          for p in _pairs), _second)  # fmt: skip


def _frame_from_axes(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Columns: unit primary, secondary made orthogonal to it, their cross product."""
    p = primary / np.linalg.norm(primary)
    s = secondary - (secondary @ p) * p
    s = s / np.linalg.norm(s)
    return np.stack([p, s, np.cross(p, s)], axis=1)


def _aligned_reference(ref_pos: np.ndarray, ref_rot: np.ndarray, names: list[str], pmap, rmap) -> np.ndarray:
    """(24, 3, 3) ``smpl_reference`` from a standing (or T-) reference pose of the BVH (positions (J, 3), rotations
    (J, 3, 3), BVH frame, y up): each SMPL joint's global rotation at that pose is the one that turns its SMPL
    rest-pose segment onto the BVH segment (``_SEGMENTS``) and SMPL's body axes (left +x, forward +z) onto the
    BVH body's (left from the hips or the shoulders, forward = left x up); bone twist is assumed neutral there."""
    from seeme_ros.body.skeleton import JOINT_INDEX, REST_JOINT_FRACTIONS

    q = {j: ref_pos[names.index(b)] for j, b in pmap.items() if b}
    up = np.array([0.0, 1.0, 0.0])

    def left(a: str, b: str) -> np.ndarray:
        v = q[a] - q[b]
        return v - (v @ up) * up

    lefts = {"hips": left("left_hip", "right_hip"), "shoulders": left("left_shoulder", "right_shoulder")}
    lefts["forward"] = np.cross(lefts["shoulders"], up)  # the second axis of sideways segments: forward
    smpl_second = {"hips": np.array([1.0, 0, 0]), "shoulders": np.array([1.0, 0, 0]), "forward": np.array([0, 0, 1.0])}
    out = np.zeros((NUM_JOINTS, 3, 3))
    for j, name in enumerate(JOINT_NAMES):
        pairs, second = _SEGMENTS[name]
        pair = next((p for p in pairs if p == "up" or (p[0] in q and p[1] in q)), None)
        if pair is None:
            raise BvhError(f"no position targets for the segment of {name} (tried {pairs})")
        if pair == "up":  # no segment: the joint is upright at the reference pose
            d_bvh, d_smpl = up, up
        else:
            d_bvh = q[pair[1]] - q[pair[0]]
            d_smpl = up if pair[2:] == ("up",) else (
                REST_JOINT_FRACTIONS[JOINT_INDEX[pair[1]]] - REST_JOINT_FRACTIONS[JOINT_INDEX[pair[0]]])  # fmt: skip
        g = _frame_from_axes(d_bvh, lefts[second]) @ _frame_from_axes(d_smpl, smpl_second[second]).T
        out[j] = g.T @ ref_rot[names.index(rmap[name])]
    return out


def _pose_is_smpl_tpose(pos: np.ndarray, names: list[str], pmap, tol_deg: float = 20.0) -> bool:
    """Whether a BVH pose (J, 3), BVH frame, is SMPL's rest T-pose up to ``tol_deg`` per segment: trunk up (+y),
    legs down, arms out along +-x (the body's left at +x), feet forward (+z)."""
    q = {j: pos[names.index(b)] for j, b in pmap.items() if b}
    want = {("pelvis", "neck"): (0, 1, 0), ("left_hip", "left_knee"): (0, -1, 0),
            ("right_hip", "right_knee"): (0, -1, 0), ("left_knee", "left_ankle"): (0, -1, 0),
            ("right_knee", "right_ankle"): (0, -1, 0), ("left_shoulder", "left_elbow"): (1, 0, 0),
            ("right_shoulder", "right_elbow"): (-1, 0, 0), ("left_elbow", "left_wrist"): (1, 0, 0),
            ("right_elbow", "right_wrist"): (-1, 0, 0), ("right_hip", "left_hip"): (1, 0, 0)}  # fmt: skip
    cos = math.cos(math.radians(tol_deg))
    for (a, b), d in want.items():
        if a not in q or b not in q:
            return False
        v = q[b] - q[a]
        if v @ np.asarray(d, float) < cos * np.linalg.norm(v):
            return False
    toes = [q[f"{s}_foot"] - q[f"{s}_ankle"] for s in ("left", "right") if f"{s}_foot" in q and f"{s}_ankle" in q]
    return all(t[2] > abs(t[0]) for t in toes)


def _pose_is_upright(pos: np.ndarray, names: list[str], pmap, tol_deg: float = 30.0) -> bool:
    q = {j: pos[names.index(b)] for j, b in pmap.items() if b}
    cos = math.cos(math.radians(tol_deg))
    for a, b, sign in (("pelvis", "neck", 1), ("left_hip", "left_ankle", -1), ("right_hip", "right_ankle", -1)):
        v = q[b] - q[a]
        if sign * v[1] < cos * np.linalg.norm(v):
            return False
    return True


def _standing_frame(pos: np.ndarray, names: list[str], pmap) -> int:
    """The motion frame (of (T, J, 3), BVH frame) where the body stands most upright: largest head-above-ankles
    height relative to the body's vertical chain lengths."""
    i = {j: names.index(b) for j, b in pmap.items() if b}
    top = i.get("head", i.get("neck"))
    low = np.minimum(pos[:, i["left_ankle"], 1], pos[:, i["right_ankle"], 1])
    return int(np.argmax(pos[:, top, 1] - low))


def rest_height(bvh: Bvh, scale: float = CMU_SCALE, family: SkeletonFamily | None = None) -> float:
    """Standing height (m) of the BVH body: rest-pose head top (end site above the head) to the lowest foot point.

    The rest pose is y up. No sole thickness is added: a BVH foot end site marks the toe tip at the sole.
    """
    fam = family or detect_family(bvh.names, bvh.source)
    rest = bvh.rest_positions()
    top = next((n for n in fam.head_top if n in bvh.names), None)
    feet = [n for n in fam.feet if n in bvh.names]
    if top is None or not feet:
        tops = "/".join(fam.head_top) or f"none in the {fam.name} family"
        raise BvhError(f"{bvh.source}: needs a head top end site ({tops}) and foot joints to measure the height")
    low = min(rest[bvh.index(n), 1] for n in feet)
    return float((rest[bvh.index(top), 1] - low) * scale)


def bone_length_height(positions: np.ndarray, names: list[str], pmap) -> float:
    """Body height (file units) of the built-in skeleton whose bones best match the BVH's: least squares over the
    segments between position targets (each targeted SMPL joint to its nearest targeted ancestor) of the median
    BVH length (positions (T, J, 3), any frame) against the built-in length per metre of height."""
    from seeme_ros.body.skeleton import REST_JOINT_FRACTIONS

    num = den = 0.0
    for j in range(1, NUM_JOINTS):
        if not pmap.get(JOINT_NAMES[j]):
            continue
        a = PARENTS[j]
        while a >= 0 and not pmap.get(JOINT_NAMES[a]):
            a = PARENTS[a]
        if a < 0:
            continue
        length = float(np.median(np.linalg.norm(positions[:, names.index(pmap[JOINT_NAMES[j]])]
                                                - positions[:, names.index(pmap[JOINT_NAMES[a]])], axis=-1)))
        f = float(np.linalg.norm(REST_JOINT_FRACTIONS[j] - REST_JOINT_FRACTIONS[a]))
        num += length * f
        den += f * f
    if den <= 0:
        raise BvhError("no bone between two position targets: cannot size the body")
    return num / den


def bvh_to_world(
    bvh: Bvh, scale: float | str | None = None, fps: float = 30.0, tpose_frame: int | None | str = "auto",
    family: SkeletonFamily | str | None = None,
) -> BvhMotion:  # fmt: skip
    """Global joints of a BVH in the z-up world (metres), resampled to ``fps``.

    scale: metres per file unit, a unit name of ``UNITS``, or None to infer the units from the body's height
    (``infer_scale``). family: a ``SkeletonFamily`` (or its name); None detects it from the joint names.
    tpose_frame: index of a calibration T-pose frame (CMU: 0) that is removed from the motion and used as the rest
    reference of the retargeting; "auto" detects one (``detect_tpose_frame``); None keeps every frame.

    Rest reference (what "zero rotation" of every SMPL joint corresponds to): the T-pose frame when there is one and
    it is SMPL's T-pose (``reference="tpose frame"``), else the hierarchy's rest pose (all rotations zero, from the
    offsets) if it is that T-pose (``"rest pose"``); otherwise the joint orientations are aligned segment by segment
    (``_aligned_reference``) on the T-pose frame, on the rest pose if it stands upright (an A-pose, another
    heading), or on the motion frame where the body stands most upright (``"aligned on frame k"``; Bandai, whose
    bones run along local x).
    """
    fam = family if isinstance(family, SkeletonFamily) else (
        FAMILY_BY_NAME[family] if family else detect_family(bvh.names, bvh.source))  # fmt: skip
    try:
        pmap, rmap = fam.maps(bvh.names)
    except BvhError as exc:
        raise BvhError(f"{bvh.source or 'BVH'}: {exc}") from None
    if tpose_frame == "auto":
        tpose_frame = detect_tpose_frame(bvh)
    pos, rot = bvh.forward()
    names = list(bvh.names)
    rest_pos = bvh.rest_positions()
    eye = np.broadcast_to(np.eye(3), rot.shape[1:]).copy()
    smpl_ref = None
    if tpose_frame is not None:
        if not 0 <= tpose_frame < bvh.num_frames:
            raise BvhError(f"{bvh.source}: T-pose frame {tpose_frame} outside 0..{bvh.num_frames - 1}")
        ref_pos, ref_rot = pos[tpose_frame], rot[tpose_frame]
        keep = np.ones(bvh.num_frames, bool)
        keep[tpose_frame] = False
        pos, rot = pos[keep], rot[keep]
        reference = "tpose frame"
        if not _pose_is_smpl_tpose(ref_pos, names, pmap):
            smpl_ref = _aligned_reference(ref_pos, ref_rot, names, pmap, rmap)
            reference = "aligned on the tpose frame"
    elif _pose_is_smpl_tpose(rest_pos, names, pmap):
        ref_rot, reference = eye, "rest pose"
    elif _pose_is_upright(rest_pos, names, pmap):
        ref_rot, reference = eye, "aligned on the rest pose"
        smpl_ref = _aligned_reference(rest_pos, eye, names, pmap, rmap)
    else:
        k = _standing_frame(pos, names, pmap)
        ref_rot, reference = eye, f"aligned on frame {k}"
        smpl_ref = _aligned_reference(pos[k], rot[k], names, pmap, rmap)
    if pos.shape[0] < 2:
        raise BvhError(f"{bvh.source}: needs at least 2 motion frames, has {pos.shape[0]}")
    # body height in file units: measured head top to sole in a T-pose / upright rest pose when the family marks the
    # head top, else fitted to the bone lengths
    top = next((n for n in fam.head_top if n in names), None)
    if top is not None and (reference in ("tpose frame", "rest pose") or reference == "aligned on the rest pose"):
        height_units, height_source = rest_height(bvh, 1.0, fam), "head top"
    else:
        height_units, height_source = bone_length_height(pos, names, pmap), "bone lengths"
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        m_per_unit, units = float(scale), f"{float(scale):g} m/unit"
    else:
        m_per_unit, units = infer_scale(height_units, scale, bvh.source)
    M = Y_UP_TO_Z_UP
    pos_w = np.einsum("ij,tkj->tki", M, pos) * m_per_unit
    rot_w = M @ rot
    t_in = np.arange(pos.shape[0]) * bvh.frame_time
    t_out = resample_times(pos.shape[0], bvh.fps, fps)
    pos_w = _resample_positions(pos_w, t_in, t_out)
    rot_w = _resample_rotations(rot_w, t_in, t_out)
    return BvhMotion(names, float(fps), pos_w, rot_w, ref_rot, float(height_units * m_per_unit), bvh.source,
                     smpl_reference=smpl_ref, family=fam.name, scale=m_per_unit, units=units, reference=reference,
                     height_source=height_source)  # fmt: skip


# ---- retargeting -------------------------------------------------------------------------------------------------


@dataclass
class RetargetResult:
    seq: SmplSequence  # world, fps of the motion
    joints: np.ndarray  # (T, 24, 3) fitted joints (world)
    target: np.ndarray  # (T, 24, 3) BVH target positions (NaN where a joint has no target)
    height_m: float
    residual_mm: float  # mean over frames and targeted joints of |fitted - target|
    residual_per_joint_mm: dict[str, float] = field(default_factory=dict)
    residual_p95_mm: float = 0.0
    iterations: int = 0
    masked_targets: int = 0  # (frame, joint) targets dropped as capture glitches (see ``retarget``)

    def summary(self) -> str:
        worst = sorted(self.residual_per_joint_mm.items(), key=lambda kv: -kv[1])[:3]
        return (
            f"height {self.height_m:.2f} m, IK residual {self.residual_mm:.1f} mm mean / {self.residual_p95_mm:.1f} mm "
            "p95 (worst: " + ", ".join(f"{k} {v:.0f}" for k, v in worst) + f"), {self.masked_targets} glitch targets "
            "dropped"
        )


def _initial_rotations(motion: BvhMotion, rotation_map: dict[str, str]) -> np.ndarray:
    """(T, 24, 3, 3) SMPL global rotations (world) from the BVH joints' rotations relative to the rest reference.

    The SMPL canonical frame (y up, facing +z, left +x) is the BVH rest frame, so a joint whose BVH global rotation is
    ``R_ref`` in the T-pose and ``M R(t)`` in the world later has the SMPL global rotation ``M R(t) R_ref^T``."""
    out = np.zeros((motion.positions.shape[0], NUM_JOINTS, 3, 3))
    for j, name in enumerate(JOINT_NAMES):
        b = motion.index(rotation_map[name])
        ref = motion.reference_rotations[b] if motion.smpl_reference is None else motion.smpl_reference[j]
        out[:, j] = motion.rotations[:, b] @ ref.T
    return out


def _local_from_global(glob: np.ndarray) -> np.ndarray:
    local = glob.copy()
    for j in range(1, NUM_JOINTS):
        local[:, j] = np.swapaxes(glob[:, PARENTS[j]], -1, -2) @ glob[:, j]
    return local


def retarget(
    motion: BvhMotion,
    height_m: float | None = None,
    position_map: dict[str, str | None] | None = None,
    rotation_map: dict[str, str] | None = None,
    iterations: int = 150,
    rotation_weight: float = 0.02,
    smooth_weight: float = 0.01,
    max_speed: float = 8.0,
    max_accel: float = 150.0,
) -> RetargetResult:
    """Fit the built-in SMPL skeleton to a BVH motion (see the module docstring). Deterministic (float64, L-BFGS).

    Loss per frame: mean squared position error (m^2) over the targeted joints + ``rotation_weight`` x mean squared
    chordal distance of each joint's global rotation to its initial (BVH-derived) rotation + ``smooth_weight`` x mean
    squared frame-to-frame change of the body-pose rotations (axis-angle, rad^2). The root is not smoothed: a
    smoothness term on it biases the first and last frames towards their neighbours.

    Capture glitches: a target moving faster than ``max_speed`` (m/s) into or out of a frame, or accelerating faster
    than ``max_accel`` (m/s^2, second difference) at it (one-frame jumps like the foot-rotation glitches noted for CMU
    22_14 / 23_14), is dropped at that frame, and so is the rotation prior of that joint and its parent there;
    smoothness then carries the fit through. Dropped targets are counted in
    ``masked_targets`` and excluded from the residual.
    """
    pmap = CMU_POSITION_MAP if position_map is None else position_map
    rmap = CMU_ROTATION_MAP if rotation_map is None else rotation_map
    height = motion.rest_height_m if height_m is None else float(height_m)
    betas = betas_for_height(height)
    targeted = [j for j, n in enumerate(JOINT_NAMES) if pmap.get(n)]
    target = np.full((motion.positions.shape[0], NUM_JOINTS, 3), np.nan)
    for j in targeted:
        target[:, j] = motion.positions[:, motion.index(pmap[JOINT_NAMES[j]])]

    n_t = motion.positions.shape[0]
    step = np.zeros((n_t + 1, NUM_JOINTS))
    if n_t > 1:
        step[1:-1] = np.linalg.norm(np.diff(np.nan_to_num(target), axis=0), axis=-1) * motion.fps
    glitch = np.maximum(step[:-1], step[1:]) > max_speed  # (T, 24): fast into or out of the frame
    if n_t > 2:
        acc = np.linalg.norm(np.diff(np.nan_to_num(target), 2, axis=0), axis=-1) * motion.fps**2
        glitch[1:-1] |= acc > max_accel
    w_pos = (~glitch[:, targeted]).astype(np.float64)
    w_rot = np.ones((n_t, NUM_JOINTS))
    for j in targeted:
        w_rot[glitch[:, j], j] = 0.0
        if PARENTS[j] >= 0:
            w_rot[glitch[:, j], PARENTS[j]] = 0.0

    init_glob = _initial_rotations(motion, rmap)
    init_local = _local_from_global(init_glob)
    body = BuiltinSkeleton()
    dt = torch.float64
    aa = mat_to_aa(torch.from_numpy(init_local)).to(dt).clone().requires_grad_(True)  # (T, 24, 3)
    tr = torch.from_numpy(np.nan_to_num(target[:, 0])).to(dt).clone().requires_grad_(True)
    be = torch.from_numpy(betas.astype(np.float64))
    tgt = torch.from_numpy(np.nan_to_num(target[:, targeted])).to(dt)
    glob0 = torch.from_numpy(init_glob).to(dt)
    idx = torch.as_tensor(targeted)
    wp = torch.from_numpy(w_pos)
    wr = torch.from_numpy(w_rot)
    opt = torch.optim.LBFGS([aa, tr], lr=1.0, max_iter=iterations, history_size=50, line_search_fn="strong_wolfe",
                            tolerance_grad=1e-10, tolerance_change=1e-14)  # fmt: skip
    n_eval = [0]

    def loss_fn():
        opt.zero_grad()
        joints, rots = body.forward(aa[:, 0], aa[:, 1:], tr, be)
        pos = ((joints[:, idx] - tgt).pow(2).sum(-1) * wp).sum() / wp.sum().clamp(min=1.0)
        rot = ((rots - glob0).pow(2).sum((-1, -2)) * wr).mean()
        smooth = aa.new_zeros(())
        if aa.shape[0] > 1:
            smooth = (aa[1:, 1:] - aa[:-1, 1:]).pow(2).sum(-1).mean()
        loss = pos + rotation_weight * rot + smooth_weight * smooth
        loss.backward()
        n_eval[0] += 1
        return loss

    opt.step(loss_fn)
    with torch.no_grad():
        joints, _ = body.forward(aa[:, 0], aa[:, 1:], tr, be)
    joints = joints.numpy()
    err = np.linalg.norm(joints[:, targeted] - target[:, targeted], axis=-1) * 1000.0  # (T, n)
    err = np.where(w_pos > 0, err, np.nan)
    a = aa.detach().numpy()
    seq = SmplSequence(a[:, 0], a[:, 1:], tr.detach().numpy(), betas, "neutral").validate()
    return RetargetResult(
        seq=seq,
        joints=joints.astype(np.float32),
        target=target.astype(np.float32),
        height_m=height,
        residual_mm=float(np.nanmean(err)),
        residual_per_joint_mm={JOINT_NAMES[j]: float(np.nanmean(err[:, k])) for k, j in enumerate(targeted)},
        residual_p95_mm=float(np.nanpercentile(err, 95)),
        iterations=n_eval[0],
        masked_targets=int((w_pos == 0).sum()),
    )


@dataclass
class BvhPerson:
    name: str
    motion: BvhMotion
    fit: RetargetResult


def joint_maps(names, family: SkeletonFamily | str | None = None) -> tuple[dict[str, str | None], dict[str, str]]:
    """(position map, rotation map) for a BVH's joint names, from its skeleton family (``detect_family``)."""
    fam = family if isinstance(family, SkeletonFamily) else (
        FAMILY_BY_NAME[family] if family else detect_family(names))  # fmt: skip
    return fam.maps(names)


def load_bvh_person(
    path, fps: float = 30.0, scale: float | str | None = None, tpose_frame: int | None | str = "auto",
    iterations: int = 150, family: SkeletonFamily | str | None = None,
) -> BvhPerson:  # fmt: skip
    """Read, convert and retarget one BVH file: skeleton family, units and rest reference as in ``bvh_to_world``
    (by default all detected)."""
    bvh = read_bvh(path)
    motion = bvh_to_world(bvh, scale=scale, fps=fps, tpose_frame=tpose_frame, family=family)
    pmap, rmap = joint_maps(bvh.names, motion.family)
    return BvhPerson(Path(path).stem, motion, retarget(motion, position_map=pmap, rotation_map=rmap,
                                                       iterations=iterations))


# ---- two-person pairs -> evaluation episode ----------------------------------------------------------------------


def floor_height(joints: np.ndarray, height_m: float) -> float:
    """Floor z estimated from fitted built-in joints (T, 24, 3): the 5th percentile over frames of the lowest sole
    point (``data.motion.sole_heights``: heels below the ankles, balls of the feet below the foot joints)."""
    from seeme_ros.data.motion import sole_heights

    return float(np.percentile(sole_heights(np.asarray(joints, np.float64), height_m).min(axis=1), 5))


def flat_floor_points(center_xy: np.ndarray, half_extent: float, spacing: float, z: float = 0.0,
                      seed: int = 0) -> np.ndarray:  # fmt: skip
    """(N, 3) float32 points on the plane z = ``z``: a jittered grid of ``spacing`` over a square of half-size
    ``half_extent`` around ``center_xy`` (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    g = np.arange(-half_extent, half_extent + 1e-9, spacing)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    xy = np.stack([xx.ravel(), yy.ravel()], -1) + rng.uniform(-0.5, 0.5, (xx.size, 2)) * spacing
    xy += np.asarray(center_xy, np.float64)[:2]
    return np.concatenate([xy, np.full((xy.shape[0], 1), z)], axis=1).astype(np.float32)


@dataclass
class BvhPair:
    """A two-person BVH capture as an evaluation episode (fields follow ``data.synthetic.Episode``)."""

    fps: float
    wearer: SmplSequence
    interactee: SmplSequence
    camera_pos: np.ndarray  # (T, 3)
    camera_quat: np.ndarray  # (T, 4) xyzw
    scene_points: np.ndarray  # (N, 3) float32, the flat floor
    scenario: str
    seed: int
    wearer_fit: RetargetResult
    interactee_fit: RetargetResult
    floor_z_removed: float  # the estimated floor height subtracted from both bodies

    def __len__(self) -> int:
        return len(self.wearer)


def load_bvh_pair(path_a, path_b, wearer: str = "B", fps: float = 30.0, scale: float | str | None = None,
                  tpose_frame: int | None | str = "auto", iterations: int = 150, floor_spacing: float = 0.05,
                  floor_margin: float = 4.0) -> BvhPair:  # fmt: skip
    """Two BVH files sharing one world frame -> an episode with ``wearer`` ("A" or "B") wearing the headset.

    Both bodies move by the same vertical offset so that the floor (estimated from both bodies' soles) is z = 0; the
    scene is that floor, sampled every ``floor_spacing`` m up to ``floor_margin`` m around both people's paths.
    The two files are cut to the shorter one's length.
    """
    if wearer not in ("A", "B"):
        raise ValueError(f"wearer must be 'A' or 'B', not {wearer!r}")
    a = load_bvh_person(path_a, fps, scale, tpose_frame, iterations)
    b = load_bvh_person(path_b, fps, scale, tpose_frame, iterations)
    n = min(len(a.fit.seq), len(b.fit.seq))
    floor = min(floor_height(a.fit.joints[:n], a.fit.height_m), floor_height(b.fit.joints[:n], b.fit.height_m))
    shift = np.array([0.0, 0.0, -floor])
    w, i = (b, a) if wearer == "B" else (a, b)
    w_seq = frames.sequence_to_frame(w.fit.seq[:n], np.eye(3), shift)
    i_seq = frames.sequence_to_frame(i.fit.seq[:n], np.eye(3), shift)
    w_fit, i_fit = _shifted(w.fit, n, shift), _shifted(i.fit, n, shift)
    _, w_rots = _fk(w_seq)
    cam_pos, cam_quat = frames.headset_pose_from_head(w_fit.joints[:, HEAD], w_rots[:, HEAD])
    paths = np.concatenate([w_fit.joints[:, 0, :2], i_fit.joints[:, 0, :2]])
    center = (paths.min(0) + paths.max(0)) / 2.0
    half = float(np.max(paths.max(0) - paths.min(0)) / 2.0 + floor_margin)
    scene = flat_floor_points(center, half, floor_spacing)
    return BvhPair(
        fps=float(fps), wearer=w_seq, interactee=i_seq, camera_pos=cam_pos.astype(np.float32),
        camera_quat=cam_quat.astype(np.float32), scene_points=scene,
        scenario=f"bvh:{a.name}+{b.name}:wearer={w.name}", seed=0, wearer_fit=w_fit, interactee_fit=i_fit,
        floor_z_removed=floor,
    )  # fmt: skip


def _fk(seq: SmplSequence):
    from seeme_ros.body.fk import sequence_joints

    return sequence_joints(seq)


def _shifted(fit: RetargetResult, n: int, shift: np.ndarray) -> RetargetResult:
    return RetargetResult(
        seq=frames.sequence_to_frame(fit.seq[:n], np.eye(3), shift),
        joints=(fit.joints[:n] + shift).astype(np.float32),
        target=(fit.target[:n] + shift).astype(np.float32),
        height_m=fit.height_m,
        residual_mm=fit.residual_mm,
        residual_per_joint_mm=dict(fit.residual_per_joint_mm),
        residual_p95_mm=fit.residual_p95_mm,
        iterations=fit.iterations,
        masked_targets=fit.masked_targets,
    )



# ---- export ------------------------------------------------------------------------------------------------------


def smpl_to_bvh(seq: SmplSequence, fps: float, scale: float = 0.01, tpose_frame: bool = True,
                tpose_root=(0.0, 100.0, 0.0), newline: str = "\n") -> str:  # fmt: skip
    """BVH text of a built-in-skeleton SMPL sequence (world, z up): SMPL joint names and tree, the built-in rest
    offsets for ``betas`` (file units = metres / ``scale``, y up), ZYX Euler channels, optionally a zero-rotation
    T-pose as frame 0, and end sites at the head top and under the toes. ``read_bvh`` + ``load_bvh_person`` read it
    back onto the same skeleton (``joint_maps`` recognises the SMPL names)."""
    from scipy.spatial.transform import Rotation

    from seeme_ros.body import skeleton as sk
    from seeme_ros.body.rotations import np_aa_to_mat

    h = float(sk.height_from_betas(seq.betas))
    rest = sk.rest_joints(h) / scale
    children = {j: [c for c in range(NUM_JOINTS) if PARENTS[c] == j] for j in range(NUM_JOINTS)}
    sole = float(sk.REST_JOINT_FRACTIONS[sk.JOINT_INDEX["left_foot"], 1] + sk.PELVIS_HEIGHT_FRACTION) * h
    ends = {
        sk.JOINT_INDEX["head"]: (0.0, float(sk.head_top_above_head(h)) / scale, 0.0),
        sk.JOINT_INDEX["left_foot"]: (0.0, -sole / scale, 0.02 / scale),
        sk.JOINT_INDEX["right_foot"]: (0.0, -sole / scale, 0.02 / scale),
    }

    def fmt(values) -> str:
        return " ".join(f"{v:.6f}" for v in values)

    out = ["HIERARCHY"]
    order: list[int] = []  # file (depth-first) order = order of the motion channels

    def write(j: int, depth: int) -> None:
        order.append(j)
        pad = "\t" * depth
        off = rest[j] - (rest[PARENTS[j]] if j else 0.0)
        out.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {JOINT_NAMES[j]}")
        out.append(pad + "{")
        out.append(f"{pad}\tOFFSET {fmt(off)}")
        ch = "CHANNELS 6 Xposition Yposition Zposition " if j == 0 else "CHANNELS 3 "
        out.append(f"{pad}\t{ch}Zrotation Yrotation Xrotation")
        for c in children[j]:
            write(c, depth + 1)
        if j in ends:
            out.extend([f"{pad}\tEnd Site", pad + "\t{", f"{pad}\t\tOFFSET {fmt(ends[j])}", pad + "\t}"])
        out.append(pad + "}")

    write(0, 0)
    local = np_aa_to_mat(np.concatenate([seq.global_orient[:, None], seq.body_pose], 1).astype(np.float64))
    local[:, 0] = Y_UP_TO_Z_UP.T @ local[:, 0]  # root: world -> BVH frame
    root = seq.transl.astype(np.float64) @ Y_UP_TO_Z_UP / scale  # M^T p as row vectors
    eul = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_euler("ZYX", degrees=True).reshape(len(seq), NUM_JOINTS, 3)
    out += ["MOTION", f"Frames: {len(seq) + int(tpose_frame)}", f"Frame Time: {1.0 / fps:.10f}"]
    if tpose_frame:
        out.append(fmt(list(tpose_root) + [0.0] * (3 * NUM_JOINTS)))
    for t in range(len(seq)):
        out.append(fmt(np.concatenate([root[t], eul[t, order].ravel()])))
    return newline.join(out) + newline
