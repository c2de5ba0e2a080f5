"""Episodes: ``generate_episode(seed, cfg)`` draws a room, two people and a scenario (retrying, deterministically,
until one fits), places everything in the world (rotation about z, translation, floor height), puts the headset on
the wearer's head (with tracking jitter) and labels every frame (talker, foot contacts, sitting, walking, hand-over).
``Episode`` is the result (docs/architecture.md)."""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch

from seeme_ros.body import frames
from seeme_ros.body import rotations as rot
from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.data import motion as mo
from seeme_ros.data.rooms import Room, Seat, generate_room
from seeme_ros.data.synthetic.config import SyntheticConfig, default_config
from seeme_ros.data.synthetic.scenarios import Context, Retry, Segment, draw_scenario, play
from seeme_ros.data.synthetic.tracks import Track

TALK_NONE, TALK_WEARER, TALK_INTERACTEE = 0, 1, 2
CONTACT_HEIGHT_M = 0.015  # a sole this close to the floor ...
CONTACT_SPEED_MPS = 0.25  # ... whose ankle moves slower than this horizontally is in contact


@dataclass
class Episode:
    """One synthetic episode in the world frame (docs/architecture.md).

    ``frame_labels``: ``talker`` (T,) int8 (0 nobody, 1 wearer, 2 interactee), ``wearer_contact`` /
    ``interactee_contact`` (T, 2) bool (left, right sole on the floor), ``wearer_sitting`` / ``interactee_sitting``
    (T,) bool, ``handover`` (T,) bool (the receiver's wrist is at the giver's hand), ``walking`` (T, 2) bool
    (wearer, interactee); with a hand-over also ``handover_giver_is_wearer`` (bool scalar) and ``handover_sides``
    (giver's hand side, receiver's wrist side: "left" / "right"). ``wearer_seat`` / ``interactee_seat``: the seat
    (world frame) the person sat on at some point of the episode, else None.
    """

    fps: float
    wearer: SmplSequence
    interactee: SmplSequence
    camera_pos: np.ndarray  # (T, 3)
    camera_quat: np.ndarray  # (T, 4) xyzw
    scene_points: np.ndarray  # (N, 3) float32
    scenario: str
    seed: int
    room: Room
    segments: list[Segment] = field(default_factory=list)
    frame_labels: dict[str, np.ndarray] = field(default_factory=dict)
    wearer_seat: Seat | None = None
    interactee_seat: Seat | None = None

    @property
    def num_frames(self) -> int:
        return len(self.wearer)


def _camera_jitter(rng, n, pos_m, rot_deg, fps):
    sig = 0.1 * fps
    dp = mo.smooth(rng.normal(0, 1, (n, 3)), sig)
    dp = dp / max(np.std(dp), 1e-9) * pos_m if pos_m > 0 else np.zeros((n, 3))
    dr = mo.smooth(rng.normal(0, 1, (n, 3)), sig)
    dr = dr / max(np.std(dr), 1e-9) * math.radians(rot_deg) if rot_deg > 0 else np.zeros((n, 3))
    return dp, rot.np_aa_to_mat(dr)


@contextmanager
def _single_torch_thread():
    """Run torch single-threaded: the generator's tensors are small, and intra-op threads on busy cores make each op
    100x slower. The previous setting is restored (process-wide; generate from one thread at a time)."""
    n = torch.get_num_threads()
    if n != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if n != 1:
            torch.set_num_threads(n)


def generate_episode(seed: int, cfg: SyntheticConfig | None = None) -> Episode:
    """The episode of ``seed`` (deterministic for a given config); see the module docstring."""
    cfg = default_config() if cfg is None else cfg
    with _single_torch_thread():
        return _generate(int(seed), cfg)


def _generate(seed: int, cfg: SyntheticConfig) -> Episode:
    rng = np.random.default_rng(int(seed))
    n = cfg.num_frames
    if n < 30:
        raise ValueError(f"episodes need at least 30 frames, got {n} (episode_seconds * fps)")
    for _attempt in range(30):
        scenario = draw_scenario(rng, cfg.scenarios)
        people = [mo.Person.sample(rng, cfg.height_range, cfg.speed_range) for _ in range(2)]
        needs_seat = scenario == "sitting"
        room = generate_room(rng, cfg.room_size, cfg.wall_height, min_free_seats=1 if needs_seat else 0,
                             min_seats=2 if needs_seat else 0)
        ctx = Context(rng, cfg, room, people)
        try:
            tracks = play(ctx, scenario)
        except Retry:
            continue
        return _assemble(ctx, tracks, seed, rng)
    raise RuntimeError(f"generate_episode({seed}): no scenario fitted in 30 attempts")


def _assemble(ctx: Context, tracks: tuple[Track, Track], seed: int, rng: np.random.Generator) -> Episode:
    cfg, n = ctx.cfg, ctx.n
    wearer_idx = int(rng.integers(2))
    order = (wearer_idx, 1 - wearer_idx)
    seqs_room = [tracks[i].sequence() for i in order]
    # world placement: rotation about z, translation, floor height
    yaw = float(rng.uniform(-np.pi, np.pi))
    R = rot.yaw_matrix(yaw)
    t = np.array([*rng.uniform(-cfg.world_offset_m, cfg.world_offset_m, 2), rng.uniform(*cfg.floor_height)])
    ctx.room.world_R, ctx.room.world_t = R, t
    points = ctx.room.sample_points(rng, cfg.scene_points, cfg.furniture_point_weight, cfg.scene_noise_m)
    points = (points.astype(np.float64) @ R.T + t).astype(np.float32)
    wearer, interactee = (frames.sequence_to_frame(s, R, t) for s in seqs_room)
    joints_w, rots_w = sequence_joints(wearer)
    cam_pos, cam_quat = frames.headset_pose_from_head(joints_w[:, mo.HEAD], rots_w[:, mo.HEAD])
    if cfg.camera_jitter_pos_m > 0 or cfg.camera_jitter_rot_deg > 0:
        dp, dr = _camera_jitter(rng, n, cfg.camera_jitter_pos_m, cfg.camera_jitter_rot_deg, cfg.fps)
        cam_pos = cam_pos + dp
        cam_quat = rot.np_mat_to_quat_xyzw(rot.np_quat_xyzw_to_mat(cam_quat) @ dr)
    joints_i, _ = sequence_joints(interactee)
    floor = t[2]

    def contact(j, h):
        low = mo.sole_heights(j.astype(np.float64), h) - floor < CONTACT_HEIGHT_M
        speed = np.linalg.norm(np.diff(j[:, [mo.LEFT_ANKLE, mo.RIGHT_ANKLE], :2], axis=0), axis=-1) * cfg.fps
        speed = np.concatenate([speed[:1], speed])
        return low & (speed < CONTACT_SPEED_MPS)

    talk = ctx.talk
    talker = np.where(talk == 0, TALK_NONE, np.where(talk == wearer_idx + 1, TALK_WEARER, TALK_INTERACTEE))
    names = {"a": "wearer" if wearer_idx == 0 else "interactee", "b": "interactee" if wearer_idx == 0 else "wearer",
             "both": "both"}
    segments = [Segment(s.label, s.start, s.stop, names.get(s.actor, s.actor)) for s in ctx.segments]
    w_tr, i_tr = tracks[order[0]], tracks[order[1]]
    labels = {
        "talker": talker.astype(np.int8),
        "wearer_contact": contact(joints_w, w_tr.p.height),
        "interactee_contact": contact(joints_i, i_tr.p.height),
        "wearer_sitting": w_tr.sit > 0.999,
        "interactee_sitting": i_tr.sit > 0.999,
        "handover": ctx.handover.copy(),
        "walking": np.stack([w_tr.walking, i_tr.walking], 1),
    }
    if ctx.handover.any():
        giver, _recv, g_side, r_side = ctx.handover_roles
        labels["handover_giver_is_wearer"] = np.array(giver is w_tr)
        labels["handover_sides"] = np.array([g_side, r_side])
    world_room = ctx.room.transformed()

    def seat_world(tr):
        if tr.used_seat is None:
            return None
        k = next(i for i, s in enumerate(ctx.room.seats) if s is tr.used_seat)
        return world_room.seats[k]

    return Episode(
        fps=cfg.fps,
        wearer=wearer,
        interactee=interactee,
        camera_pos=cam_pos.astype(np.float32),
        camera_quat=cam_quat.astype(np.float32),
        scene_points=points,
        scenario="+".join(ctx.phases),
        seed=int(seed),
        room=world_room,
        segments=segments,
        frame_labels=labels,
        wearer_seat=seat_world(w_tr),
        interactee_seat=seat_world(i_tr),
    )
