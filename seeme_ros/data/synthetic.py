"""Seeded synthetic two-person social interactions in furnished rooms (the training data of the shipped model).

``generate_episode(seed, cfg)`` builds one episode: a random room (``rooms.py``), two people of random size and style
(``motion.py``) and one or two scenario phases among approach (possibly around furniture), standing conversation with
turn-taking, walking side by side, sitting (seated pairs, sit-down / stand-up) and hand-over. Which person wears the
headset is drawn per episode. The wearer's body depends on the interactee's and on the room through the scenario
geometry (distance and mutual facing, seats, paths around furniture), gaze (head turned to the other's head),
turn-taking (the talker gestures, the listener nods with still arms) and contact (hand-over wrists meet).

Everything is generated in a room frame (z up, floor at z = 0) and moved into the world by a random rotation about z
and translation (floor at ``floor_z``). Same seed and config give identical arrays. ``noisy_interactee`` simulates an
EgoHMR-style estimate of the interactee as seen from the headset.
"""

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

SCENARIOS = ("approach", "conversation", "side_by_side", "sitting", "handover")
SPLITS = ("train", "val", "test")
TALK_NONE, TALK_WEARER, TALK_INTERACTEE = 0, 1, 2
CONTACT_HEIGHT_M = 0.015  # a sole this close to the floor ...
CONTACT_SPEED_MPS = 0.25  # ... whose ankle moves slower than this horizontally is in contact


# ---- configuration ------------------------------------------------------------------------------------------------


@dataclass
class ScenarioWeights:
    approach: float = 0.25
    conversation: float = 0.15
    side_by_side: float = 0.2
    sitting: float = 0.25
    handover: float = 0.15


@dataclass
class SplitRanges:
    """Disjoint seed ranges: split ``s`` uses seeds ``[start, start + size)``."""

    train_start: int = 0
    val_start: int = 1_000_000
    test_start: int = 2_000_000
    size: int = 1_000_000


@dataclass
class InteracteeNoise:
    """EgoHMR-style estimation noise on the interactee (``noisy_interactee``)."""

    orient_sigma_deg: float = 4.0  # global_orient, per frame
    pose_sigma_deg: float = 6.0  # each body_pose joint, per frame
    correlation_frames: float = 3.0  # temporal smoothing of the noise (Gaussian sigma, frames); 0 = white
    transl_sigma_m: float = 0.03  # translation noise at zero distance
    transl_sigma_per_m: float = 0.03  # growth with the distance to the camera
    depth_factor: float = 2.0  # extra noise along the viewing ray (monocular depth is the weak direction)
    betas_sigma: float = 0.1
    dropout_rate_hz: float = 0.15  # tracking dropouts per second
    dropout_frames: tuple[int, int] = (4, 30)
    fov_deg: float = 64.0  # horizontal field of view; the interactee's pelvis outside it is invalid (0 = off)


@dataclass
class SyntheticConfig:
    """Generator settings; defaults equal config/data/synthetic.yaml (a test checks they agree)."""

    fps: float = 30.0
    episode_seconds: float = 10.0
    scene_points: int = 20000
    scene_noise_m: float = 0.005
    furniture_point_weight: float = 2.0  # furniture surfaces get this many times more points per m^2
    camera_jitter_pos_m: float = 0.002  # headset tracking jitter (0 = exact head pose)
    camera_jitter_rot_deg: float = 0.2
    height_range: tuple[float, float] = (1.50, 1.95)
    speed_range: tuple[float, float] = (0.6, 1.5)
    conversation_distance: tuple[float, float] = (0.9, 1.6)  # pelvis to pelvis, standing
    handover_distance: tuple[float, float] = (0.75, 0.95)
    side_by_side_distance: tuple[float, float] = (0.6, 1.0)
    room_size: tuple[float, float] = (3.5, 9.0)
    wall_height: tuple[float, float] = (2.4, 3.0)
    floor_height: tuple[float, float] = (-1.0, 1.0)  # world z of the floor
    world_offset_m: float = 5.0  # room corner placed uniformly in [-x, x]^2
    two_phase_prob: float = 0.5  # probability that a scenario gets its optional second phase
    scenarios: ScenarioWeights = field(default_factory=ScenarioWeights)
    splits: SplitRanges = field(default_factory=SplitRanges)
    noise: InteracteeNoise = field(default_factory=InteracteeNoise)

    @property
    def num_frames(self) -> int:
        return int(round(self.episode_seconds * self.fps))

    @classmethod
    def from_yaml(cls, path: str = "data/synthetic") -> SyntheticConfig:
        """Load a YAML file (a path or a config name resolved by ``seeme_ros.config.find_config``)."""
        from seeme_ros.config import load_dataclass, load_yaml

        return load_dataclass(cls, load_yaml(path), "synthetic")


_DEFAULT_CFG: SyntheticConfig | None = None


def default_config() -> SyntheticConfig:
    global _DEFAULT_CFG
    if _DEFAULT_CFG is None:
        _DEFAULT_CFG = SyntheticConfig.from_yaml()
    return _DEFAULT_CFG


# ---- episode ------------------------------------------------------------------------------------------------------


@dataclass
class Segment:
    """A labelled frame range ``[start, stop)``; ``actor`` is "wearer", "interactee" or "both"."""

    label: str
    start: int
    stop: int
    actor: str = "both"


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


# ---- one person's track -------------------------------------------------------------------------------------------


class _Retry(Exception):
    """The drawn scenario does not fit this room; draw again (deterministically, from the same generator)."""


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _smoothstep(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10 - 15 * u + 6 * u * u)


class Track:
    """One person's motion over the episode in the room frame, built activity by activity in time order.

    Each activity fills its frames' leg parameters (gait phase and amplitudes, sitting blend, heading, support) and
    commits them: FK in the body frame and the foot-pinned root integration continuing from the previous frame.
    """

    def __init__(self, person: mo.Person, n: int, fps: float, xy, psi: float):
        self.p = person
        self.n, self.fps = n, fps
        self.phi = np.zeros(n)
        self.a_s = np.zeros(n)
        self.a_l = np.zeros(n)
        self.sit = np.zeros(n)
        self.lean = np.zeros(n)  # extra trunk lean of sit transitions (pelvis + spine)
        self.psi = np.full(n, float(psi))
        self.support = np.full(n, mo.SUPPORT_BOTH)
        self.walking = np.zeros(n, bool)
        self.seat_angles = (1.5, 1.5)
        self.seat: Seat | None = None  # the seat the person is on now
        self.used_seat: Seat | None = None  # the seat the person sat on during the episode
        self.xy0 = np.asarray(xy, np.float64)
        self.root_xy = np.zeros((n, 2))
        self.joints_b = np.zeros((n, mo.NJ, 3))
        self.rots_b = np.zeros((n, mo.NJ, 3, 3))
        self.sup = np.zeros((n, 3, 2))
        self.t = 0
        self._tables: dict[float, mo.GaitTable] = {}
        self.upper = np.zeros((n, mo.NJ, 3))  # upper-body angle offsets added at the end
        self.ik: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = []  # (side, shoulder, elbow, weight)

    # state
    def table(self, speed: float) -> mo.GaitTable:
        """Gait table at the stride amplitude of ``speed`` (cached)."""
        scale = round(self.p.stride_scale(speed), 3)
        if scale not in self._tables:
            self._tables[scale] = mo.GaitTable(self.p, scale)
        return self._tables[scale]

    @property
    def pos(self) -> np.ndarray:
        return self.root_xy[self.t - 1] if self.t > 0 else self.xy0

    @property
    def heading(self) -> float:
        return float(self.psi[self.t - 1]) if self.t > 0 else float(self.psi[0])

    def leg_angles(self, sl: slice) -> np.ndarray:
        e = mo.gait_pose(self.p, self.phi[sl], self.a_s[sl], self.a_l[sl])
        w = _smoothstep(self.sit[sl])
        if np.any(w > 0):
            es = mo.sit_angles(self.p, *self.seat_angles, len(w))
            e = (1 - w)[:, None, None] * e + w[:, None, None] * es
        lean = self.lean[sl]
        e[:, 0, 0] += 0.6 * lean
        e[:, mo.J["left_hip"], 0] -= 0.6 * lean
        e[:, mo.J["right_hip"], 0] -= 0.6 * lean
        e[:, mo.J["spine1"], 0] += 0.25 * lean
        e[:, mo.J["spine2"], 0] += 0.15 * lean
        e[:, mo.J["neck"], 0] -= 0.3 * lean
        return e

    def commit(self, t1: int) -> None:
        t0, t1 = self.t, min(t1, self.n)
        if t1 <= t0:
            return
        sl = slice(t0, t1)
        joints, rots = mo.fk_body(mo.euler_mats(self.leg_angles(sl)), self.p.height)
        self.joints_b[sl], self.rots_b[sl] = joints, rots
        self.sup[sl] = mo.support_points(joints)
        start = int(self.support[t0 - 1]) if t0 > 0 else mo.SUPPORT_BOTH
        self.support[sl] = mo.resolve_support(mo.sole_heights(joints, self.p.height), self.phi[sl], self.support[sl],
                                              start)
        prev = (self.sup[t0 - 1], float(self.psi[t0 - 1])) if t0 > 0 else None
        self.root_xy[sl] = mo.integrate_root(self.sup[sl], self.psi[sl], self.support[sl], self.pos, prev)
        self.t = t1

    def _hold(self, t1: int) -> None:
        sl = slice(self.t, min(t1, self.n))
        if self.t > 0:
            self.phi[sl] = self.phi[self.t - 1]
            self.sit[sl] = self.sit[self.t - 1]
            self.psi[sl] = self.psi[self.t - 1]
        self.support[sl] = mo.SUPPORT_BOTH

    # activities
    def stand(self, t1: int) -> None:
        self._hold(t1)
        self.sit[self.t:t1] = 0.0
        self.commit(t1)

    def seated(self, t1: int, seat: Seat, solver: mo.SeatSolver) -> None:
        self.seat = self.used_seat = seat
        self.seat_angles = solver.solve(seat.height)
        self._hold(t1)
        self.sit[self.t:t1] = 1.0
        self.commit(t1)

    def sit_transition(self, seconds: float, down: bool) -> int:
        t0 = self.t
        k = max(int(seconds * self.fps), 2)
        t1 = min(t0 + k, self.n)
        self._hold(t1)
        u = (np.arange(t0, t1) - t0 + 1) / k
        self.sit[t0:t1] = u if down else 1 - u
        self.lean[t0:t1] = 0.55 * np.sin(np.pi * u)
        self.commit(t1)
        return t1

    def turn(self, target_psi: float, rate: float = 1.6) -> int:
        """Step in place while turning to ``target_psi`` (pivoting on the stance foot, no skating)."""
        start = self.heading
        delta = float(_wrap(target_psi - start))
        if abs(delta) < math.radians(8):
            return self.t
        t0 = self.t
        k = int(max(0.9, abs(delta) / rate + 0.4) * self.fps)
        t1 = min(t0 + k, self.n)
        u = (np.arange(t0, t1) - t0 + 1) / k
        phi0 = self.phi[t0 - 1] if t0 > 0 else 0.0
        phi0 = math.floor(phi0) + (1.0 if phi0 % 1 > 0 else 0.0)  # start at a left heel strike
        self.phi[t0:t1] = phi0 + np.arange(1, t1 - t0 + 1) * 1.2 / self.fps
        env = np.sin(np.pi * u) ** 0.5
        self.a_l[t0:t1] = 0.45 * env
        self.a_s[t0:t1] = 0.0
        self.psi[t0:t1] = start + delta * _smoothstep((u - 0.1) / 0.8)
        self.support[t0:t1] = np.where(self.a_l[t0:t1] > 0.02, mo.SUPPORT_AUTO, mo.SUPPORT_BOTH)
        self.sit[t0:t1] = 0.0
        self.commit(t1)
        return t1

    def walk(self, path: np.ndarray, t_max: int | None = None, speed: float | None = None,
             face: np.ndarray | None = None, carrot: np.ndarray | None = None, stop: bool = True,
             phase: float = 0.0) -> int:
        """Walk along ``path`` (K, 2) from the current position; returns the frame after the stop.

        The heading pursues a point 0.7 m ahead on the path (``face`` instead during the last 0.3 m), the cadence
        follows ``carrot`` (per-frame target arc length on the path) when given, and the amplitude ramps down so that
        the walk stops at the path's end. ``phase``: gait phase of the first step (0 = left foot first).
        """
        n, fps = self.n, self.fps
        dt = 1.0 / fps
        t_max = n if t_max is None else min(t_max, n)
        v = self.p.speed if speed is None else speed
        tab = self.table(v)
        f = v / tab.stride
        seg = np.diff(path, axis=0)
        seglen = np.maximum(np.linalg.norm(seg, axis=1), 1e-9)
        cum = np.concatenate([[0.0], np.cumsum(seglen)])
        total = float(cum[-1])
        x = np.array(self.pos, np.float64)
        psi = self.heading
        phi = float(self.phi[self.t - 1]) if self.t > 0 else 0.0
        phi = math.floor(phi) + (1.0 if phi % 1 > 0 else 0.0) + phase
        amp = 0.0
        ramp_cycles = 0.6  # amplitude ramps over 0.6 gait cycle
        ramp = f / ramp_cycles
        stop_dist = tab.stop_distance(ramp_cycles)
        stopping = False
        s_prev = 0.0
        old, sole = tab.lookup(phi, amp)
        psi_old = psi
        sup = int(self.support[self.t - 1]) if self.t > 0 else mo.SUPPORT_BOTH
        t = self.t
        end = t_max
        while t < t_max:
            ab = x[None] - path[:-1]
            u = np.clip((ab * seg).sum(1) / seglen**2, 0.0, 1.0)
            d = np.linalg.norm(ab - u[:, None] * seg, axis=1)
            s_all = cum[:-1] + u * seglen
            d = np.where(s_all >= s_prev - 0.5, d, np.inf)
            k = int(np.argmin(d))
            s_proj = float(s_all[k])
            s_prev = max(s_prev, s_proj)
            rem = total - s_proj
            if stop and rem < 1.0:
                # near the end: signed distance along the last segment (negative: overshoot) when on the line,
                # else the straight distance (the pursuit is still closing in)
                to_end = path[-1] - x
                along = float(to_end @ seg[-1]) / seglen[-1]
                lateral = abs(float(to_end[0] * seg[-1][1] - to_end[1] * seg[-1][0])) / seglen[-1]
                rem = along if lateral < 0.12 or along < 0.5 else float(np.hypot(*to_end))
            if stop and (stopping or rem < stop_dist):
                # closed-loop stop: the distance still walked scales with amp^2
                stopping = True
                target = math.sqrt(max(rem, 0.0) / stop_dist)
                amp = max(min(amp, target), amp - 2.5 * ramp * dt)
                if amp < 0.04:
                    amp = 0.0
                if amp == 0.0:
                    end = t
                    break
            else:
                amp = min(1.0, amp + ramp * dt)
            rate = f
            if carrot is not None:
                rate *= float(np.clip(1.0 + 0.6 * (carrot[t] - s_proj), 0.6, 1.4))
            phi += rate * dt
            ahead = min(s_proj + 0.7, total)
            kk = min(int(np.searchsorted(cum, ahead, side="right")) - 1, len(seg) - 1)
            look = path[kk] + seg[kk] * (ahead - cum[kk]) / seglen[kk]
            if face is not None and rem < 0.3:
                look = face
            dl = look - x
            if np.hypot(*dl) > 0.1:
                err = float(_wrap(math.atan2(dl[1], dl[0]) - psi))
                psi += float(np.clip(4.5 * err * dt, -2.5 * dt, 2.5 * dt))
            new, sole = tab.lookup(phi, amp)
            sup = mo.SUPPORT_BOTH if amp <= 0.02 else mo.choose_support(sup, sole[0], sole[1], phi)
            c, s = math.cos(psi), math.sin(psi)
            co, so = math.cos(psi_old), math.sin(psi_old)
            pn, po = new[sup], old[sup]
            x = x - np.array([c * pn[0] - s * pn[1] - (co * po[0] - so * po[1]),
                              s * pn[0] + c * pn[1] - (so * po[0] + co * po[1])])
            self.phi[t], self.a_s[t], self.a_l[t], self.psi[t] = phi, amp * tab.scale, amp, psi
            self.support[t] = mo.SUPPORT_AUTO if sup != mo.SUPPORT_BOTH else mo.SUPPORT_BOTH
            self.walking[t] = amp > 0.0
            self.sit[t] = 0.0
            old, psi_old = new, psi
            t += 1
        self.commit(end)
        return end

    # results
    def root_z(self) -> np.ndarray:
        return -mo.lowest_sole(self.joints_b, self.p.height)

    def head_room(self) -> np.ndarray:
        """Approximate head positions (T, 3) in the room frame (before gaze and gestures)."""
        rz = mo.rotz2(self.psi)
        xy = self.root_xy + np.einsum("tij,tj->ti", rz, self.joints_b[:, mo.HEAD, :2])
        return np.concatenate([xy, (self.root_z() + self.joints_b[:, mo.HEAD, 2])[:, None]], axis=1)

    def full_angles(self) -> np.ndarray:
        return self.leg_angles(slice(0, self.n)) + self.upper

    def local_mats(self) -> np.ndarray:
        mats = mo.euler_mats(self.full_angles())
        for side, shoulder, elbow, w in self.ik:
            for j, r in ((mo.J[side + "_shoulder"], shoulder), (mo.J[side + "_elbow"], elbow)):
                on = w > 0
                mats[on, j] = mo.slerp_mats(mats[on, j], r[on], w[on])
        return mats

    def room_fk(self, mats: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Joints (T, 24, 3) and global rotations in the room frame for the current pose."""
        mats = self.local_mats() if mats is None else mats
        joints, rots = mo.fk_body(mats, self.p.height)
        r3 = rot.yaw_matrix(self.psi)
        root = np.concatenate([self.root_xy, self.root_z()[:, None]], axis=1)
        return joints @ np.swapaxes(r3, -1, -2) + root[:, None], r3[:, None] @ rots

    def sequence(self) -> SmplSequence:
        mats = self.local_mats()
        go = rot.np_mat_to_aa(rot.yaw_matrix(self.psi) @ mo.BASE @ mats[:, 0])
        bp = rot.np_mat_to_aa(mats[:, 1:])
        transl = np.concatenate([self.root_xy, self.root_z()[:, None]], axis=1)
        return SmplSequence(go, bp, transl, self.p.betas, "neutral")


# ---- scenario helpers ---------------------------------------------------------------------------------------------


class _Ctx:
    def __init__(self, rng: np.random.Generator, cfg: SyntheticConfig, room: Room, people: list[mo.Person]):
        self.rng, self.cfg, self.room, self.people = rng, cfg, room, people
        self.n, self.fps = cfg.num_frames, cfg.fps
        self.segments: list[Segment] = []
        self.phases: list[str] = []
        self.talk = np.zeros(self.n, np.int8)  # 0 nobody, 1 person a, 2 person b
        self.conversing = np.zeros(self.n, bool)
        self.handover = np.zeros(self.n, bool)
        self.look_ahead = np.zeros((self.n, 2), bool)  # per person: gaze on the way ahead instead of the other
        self.solvers: list[mo.SeatSolver | None] = [None, None]
        self.handover_roles: tuple | None = None
        self.arms_busy = np.zeros(self.n)  # 1 while a hand-over drives the arms (no gestures then)

    def frames(self, seconds: float) -> int:
        return int(round(seconds * self.fps))

    def seg(self, label: str, start: int, stop: int, actor: str = "both") -> None:
        if stop > start:
            self.segments.append(Segment(label, int(start), int(min(stop, self.n)), actor))


def _facing_pair(ctx: _Ctx, d: float, clearance: float = 0.45, tries: int = 60):
    """Two free standing spots ``d`` apart with nothing between them: (a (2,), b (2,))."""
    rng, room = ctx.rng, ctx.room
    for _ in range(tries):
        a = room.sample_free(rng, clearance)
        if a is None:
            continue
        th = rng.uniform(-np.pi, np.pi)
        b = a + d * np.array([np.cos(th), np.sin(th)])
        between = a + np.linspace(0, 1, 7)[:, None] * (b - a)
        if room.is_free(b, clearance) and np.all(room.is_free(between, 0.2)):
            return a, b
    raise _Retry("no free facing pair")


def _turns(ctx: _Ctx, start: int, stop: int, first: int | None = None) -> None:
    """Turn-taking between person a (1) and b (2) over [start, stop)."""
    rng = ctx.rng
    who = int(rng.integers(1, 3)) if first is None else first
    t = start
    while t < stop:
        dur = ctx.frames(rng.uniform(1.5, 4.0))
        ctx.talk[t:min(t + dur, stop)] = who
        t += dur
        gap = ctx.frames(rng.uniform(0.0, 0.5))
        t += gap
        who = 3 - who
    ctx.conversing[start:stop] = True


def _converse(ctx: _Ctx, a: Track, b: Track, start: int, stop: int, label: str = "conversation") -> None:
    a.stand(stop) if a.seat is None else a.seated(stop, a.seat, _solver(ctx, a.p))
    b.stand(stop) if b.seat is None else b.seated(stop, b.seat, _solver(ctx, b.p))
    _turns(ctx, start, stop)
    ctx.seg(label, start, stop)


def _solver(ctx: _Ctx, p: mo.Person) -> mo.SeatSolver:
    k = ctx.people.index(p)
    if ctx.solvers[k] is None:
        ctx.solvers[k] = mo.SeatSolver(p)
    return ctx.solvers[k]


def _standing_spot_for_seat(track_person: mo.Person, seat: Seat, solver: mo.SeatSolver) -> tuple[np.ndarray, float]:
    """Root position and heading of a person standing in front of ``seat`` ready to sit down on it (the same feet
    position as when seated)."""
    h, k = solver.solve(seat.height)
    e_sit = mo.sit_angles(track_person, h, k, 1)
    e_stand = mo.gait_pose(track_person, np.zeros(1), np.zeros(1), np.zeros(1))
    j, _ = mo.fk_body(mo.euler_mats(np.concatenate([e_sit, e_stand])), track_person.height)
    sp = mo.support_points(j)[:, 2]
    r = mo.rotz2(seat.yaw)
    feet = seat.position[:2] + r @ sp[0]
    return feet - r @ sp[1], seat.yaw


def _track_on_seat(ctx: _Ctx, p: mo.Person, seat: Seat) -> Track:
    tr = Track(p, ctx.n, ctx.fps, seat.position[:2], seat.yaw)
    tr.seat = tr.used_seat = seat
    tr.seat_angles = _solver(ctx, p).solve(seat.height)
    return tr


def _face(tr_pos, other_pos) -> float:
    d = np.asarray(other_pos) - np.asarray(tr_pos)
    return float(math.atan2(d[1], d[0]))


# ---- scenarios ----------------------------------------------------------------------------------------------------


def _sc_conversation(ctx: _Ctx, handover: bool = False) -> tuple[Track, Track]:
    rng = ctx.rng
    dr = ctx.cfg.handover_distance if handover else ctx.cfg.conversation_distance
    a_xy, b_xy = _facing_pair(ctx, rng.uniform(*dr))
    ta = Track(ctx.people[0], ctx.n, ctx.fps, a_xy, _face(a_xy, b_xy) + rng.normal(0, 0.12))
    tb = Track(ctx.people[1], ctx.n, ctx.fps, b_xy, _face(b_xy, a_xy) + rng.normal(0, 0.12))
    if handover:
        _converse(ctx, ta, tb, 0, ctx.n, "conversation")
        planned = _plan_handover(ctx, ta, tb, min(ctx.frames(rng.uniform(0.8, 5.0)), ctx.n - ctx.frames(3.0)))
        ctx.phases.append("handover" if planned else "conversation")
    else:
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, 0, ctx.n)
    return ta, tb


def _path_prefix(path: np.ndarray, length: float) -> np.ndarray:
    """The first ``length`` metres of a polyline (K, 2)."""
    seglen = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    length = float(np.clip(length, 1e-3, cum[-1]))
    k = min(int(np.searchsorted(cum, length, side="right")) - 1, len(seglen) - 1)
    end = path[k] + (path[k + 1] - path[k]) * (length - cum[k]) / max(seglen[k], 1e-9)
    return np.concatenate([path[: k + 1], end[None]])


def _approach_paths(ctx: _Ctx, d: float, both: bool) -> tuple[np.ndarray, np.ndarray, bool]:
    """Paths of an approach: a collision-free path between two free spots, walked by a alone (stopping ``d`` short
    of b) or by both (meeting ``d`` apart, each covering a share proportional to its speed). Returns (a's path, b's
    path (a single point when b stands), whether the path goes around furniture); prefers detours half of the time."""
    rng, room = ctx.rng, ctx.room
    want_detour = rng.random() < 0.5
    best = None
    for _ in range(30):
        a, b = room.sample_free(rng, 0.45), room.sample_free(rng, 0.45)
        if a is None or b is None:
            continue
        path = room.plan_path(a, b, 0.4)
        if path is None:
            continue
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        if not d + (2.5 if both else 1.8) <= length <= d + 7.0:
            continue
        detour = len(path) > 2
        if best is None or detour == want_detour:
            best = (path, length, detour)
        if detour == want_detour:
            break
    if best is None:
        raise _Retry("no approach path")
    path, length, detour = best
    if both:
        va, vb = ctx.people[0].speed, ctx.people[1].speed
        share = (length - d) * va / (va + vb)
        a_path, b_path = _path_prefix(path, share), _path_prefix(path[::-1], length - d - share)
    else:
        a_path, b_path = _path_prefix(path, length - d), path[-1:]
    gap = float(np.linalg.norm(a_path[-1] - b_path[-1]))
    if gap < 0.8 or gap > 1.8:
        raise _Retry("approach ends too close or too far")
    return a_path, b_path, detour


def _sc_approach(ctx: _Ctx) -> tuple[Track, Track]:
    rng, cfg = ctx.rng, ctx.cfg
    then_handover = rng.random() < cfg.two_phase_prob * 0.6
    d = rng.uniform(*(cfg.handover_distance if then_handover else cfg.conversation_distance))
    both = rng.random() < 0.4
    a_path, b_path, detour = _approach_paths(ctx, max(d, 0.85), both)
    a_fin, b_fin = a_path[-1], b_path[-1]
    ta = Track(ctx.people[0], ctx.n, ctx.fps, a_path[0], _face(a_path[0], a_path[1]) + rng.normal(0, 0.4))
    s0 = ctx.frames(rng.uniform(0.0, 1.0))
    ta.stand(s0)
    if both:
        tb = Track(ctx.people[1], ctx.n, ctx.fps, b_path[0], _face(b_path[0], b_path[1]) + rng.normal(0, 0.4))
        tb.stand(s0)
        e1 = ta.walk(a_path, face=b_fin)
        e2 = tb.walk(b_path, face=a_fin)
        arrive = max(e1, e2)
        ctx.seg("walk", s0, e1, "a")
        ctx.seg("walk", s0, e2, "b")
    else:
        tb = Track(ctx.people[1], ctx.n, ctx.fps, b_fin, _face(b_fin, a_path[0]) + rng.normal(0, 0.6))
        arrive = ta.walk(a_path, face=b_fin)
        ctx.seg("walk", s0, arrive, "a")
        # b turns towards the approaching person when they are about 1.5 s away
        t_turn = max(int(arrive - 1.5 * ctx.fps), s0)
        tb.stand(t_turn)
        tb.turn(_face(b_fin, a_fin))
        arrive = max(arrive, tb.t)
    ctx.look_ahead[: arrive, 0] = ta.walking[:arrive]
    ctx.look_ahead[: arrive, 1] = tb.walking[:arrive]
    label = "approach_around" if detour else "approach"
    ctx.phases.append(label)
    ctx.seg(label, 0, arrive)
    if arrive >= ctx.n - ctx.frames(1.0):
        ta.stand(ctx.n)
        tb.stand(ctx.n)
        return ta, tb
    # both stand still facing each other (a final small turn if the heading drifted)
    for tr, other in ((ta, tb), (tb, ta)):
        tr.stand(arrive)
        tr.turn(_face(tr.pos, other.pos))
    _check_distance(ta, tb, cfg.handover_distance if then_handover else cfg.conversation_distance)
    start = max(ta.t, tb.t)
    if then_handover:
        _converse(ctx, ta, tb, start, ctx.n)
        ho = min(start + ctx.frames(rng.uniform(0.3, 1.5)), ctx.n - ctx.frames(3.0))
        planned = ho > start and _plan_handover(ctx, ta, tb, ho)
        ctx.phases.append("handover" if planned else "conversation")
    else:
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, start, ctx.n)
    return ta, tb


def _check_distance(ta: Track, tb: Track, drawn: tuple[float, float], slack: float = 0.1) -> None:
    """Turning in place pivots on the feet and shifts the pelvis a little: reject the rare layouts where the
    distance left the drawn range by more than ``slack``."""
    d = float(np.linalg.norm(ta.pos - tb.pos))
    if not drawn[0] - slack <= d <= drawn[1] + slack:
        raise _Retry(f"distance {d:.2f} m after turning")


def _offset_path(path: np.ndarray, off: float) -> np.ndarray:
    seg = np.diff(path, axis=0)
    nrm = np.stack([-seg[:, 1], seg[:, 0]], 1) / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
    vn = np.concatenate([nrm[:1], nrm[:-1] + nrm[1:], nrm[-1:]])
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-9)
    cosh = np.concatenate([[1.0], (nrm[:-1] * nrm[1:]).sum(1) * 0.5 + 0.5, [1.0]])
    scale = 1.0 / np.sqrt(np.maximum(cosh, 0.25))  # miter, limited to 2x
    return path + off * vn * scale[:, None]


def _sc_side_by_side(ctx: _Ctx) -> tuple[Track, Track]:
    rng, cfg, room = ctx.rng, ctx.cfg, ctx.room
    d = rng.uniform(*cfg.side_by_side_distance)
    clear = 0.3 + d / 2
    v = float(np.clip(0.5 * (ctx.people[0].speed + ctx.people[1].speed), 0.6, 1.4))
    stop_early = rng.random() < cfg.two_phase_prob
    walk_s = rng.uniform(4.0, 6.5) if stop_early else cfg.episode_seconds + 1.0
    need = v * walk_s
    start = room.sample_free(rng, clear)
    if start is None:
        raise _Retry("no room to walk side by side")
    pts = [start]
    length = 0.0
    for _ in range(25):
        if length >= need:
            break
        nxt = room.sample_free(rng, clear)
        if nxt is None or np.linalg.norm(nxt - pts[-1]) < 1.5:
            continue
        leg = room.plan_path(pts[-1], nxt, clear)
        if leg is None:
            continue
        if len(pts) > 1:  # no sharp U-turns
            d0 = pts[-1] - pts[-2]
            d1 = leg[1] - leg[0]
            if (d0 @ d1) / (np.linalg.norm(d0) * np.linalg.norm(d1) + 1e-9) < -0.3:
                continue
        pts.extend(list(leg[1:]))
        length += float(np.linalg.norm(np.diff(leg, axis=0), axis=1).sum())
    if length < min(need, 2.5):
        raise _Retry("side-by-side path too short")
    center = np.array(pts)
    # trim the centre path to the walking length
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(center, axis=0), axis=1))])
    if cum[-1] > need:
        k = int(np.searchsorted(cum, need))
        end = center[k - 1] + (center[k] - center[k - 1]) * (need - cum[k - 1]) / (cum[k] - cum[k - 1])
        center = np.concatenate([center[:k], end[None]])
        cum = np.concatenate([cum[:k], [need]])
    left_is_a = rng.random() < 0.5
    paths = [_offset_path(center, d / 2 if left_is_a else -d / 2), _offset_path(center, -d / 2 if left_is_a else d / 2)]
    for pth in paths:
        dense = np.concatenate([pth[i] + np.linspace(0, 1, 8)[:, None] * (pth[i + 1] - pth[i])
                                for i in range(len(pth) - 1)])
        if not np.all(room.is_free(dense, 0.25)):
            raise _Retry("side-by-side offset path hits furniture")
    psi0 = _face(center[0], center[1])
    ta = Track(ctx.people[0], ctx.n, ctx.fps, paths[0][0], psi0)
    tb = Track(ctx.people[1], ctx.n, ctx.fps, paths[1][0], psi0)
    in_step = rng.random() < 0.4
    if in_step:  # same stride length, hence the same cadence at the same speed
        tb.p.stride *= ta.table(v).stride / tb.table(v).stride
        tb._tables.clear()
    s0 = ctx.frames(rng.uniform(0.0, 0.6))
    t = (np.arange(ctx.n) - s0) / ctx.fps
    s_center = v * np.maximum(t - 0.3, 0.0)
    ends = []
    for tr, pth in ((ta, paths[0]), (tb, paths[1])):
        pcum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pth, axis=0), axis=1))])
        carrot = np.interp(s_center, cum, pcum)
        tr.stand(s0)
        phase = 0.0 if (tr is ta or in_step) else float(rng.uniform(0.2, 0.8))
        ends.append(tr.walk(pth, speed=v, carrot=carrot, phase=phase))
    ctx.look_ahead[:, 0] = ta.walking
    ctx.look_ahead[:, 1] = tb.walking
    stop = max(ends)
    ctx.phases.append("side_by_side")
    ctx.seg("side_by_side", s0, stop)
    _turns(ctx, s0, stop)
    ctx.conversing[s0:stop] = False  # talking while walking: gaze mostly ahead
    if stop < ctx.n - ctx.frames(1.5):
        for tr, other in ((ta, tb), (tb, ta)):
            tr.stand(stop)
            tr.turn(_face(tr.pos, other.pos))
        _check_distance(ta, tb, cfg.side_by_side_distance)
        start = max(ta.t, tb.t)
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, start, ctx.n)
    else:
        ta.stand(ctx.n)
        tb.stand(ctx.n)
    return ta, tb


def _seat_pairs(room: Room) -> list[tuple[Seat, Seat]]:
    out = []
    for i, s in enumerate(room.seats):
        for t in room.seats[i + 1:]:
            d = t.position[:2] - s.position[:2]
            dist = float(np.linalg.norm(d))
            if not 0.5 <= dist <= 2.6:
                continue
            ang_s = abs(_wrap(math.atan2(d[1], d[0]) - s.yaw))
            ang_t = abs(_wrap(math.atan2(-d[1], -d[0]) - t.yaw))
            if ang_s < math.radians(100) and ang_t < math.radians(100):
                out.append((s, t))
    return out


def _stand_near_seat(ctx: _Ctx, seat: Seat, anchor: np.ndarray | None = None) -> np.ndarray:
    """A free standing spot in front of ``seat`` (1.0-1.6 m from it), or, with ``anchor`` (where the seat's user
    stands before sitting down / after standing up), at a conversational distance in front of the anchor."""
    rng, room = ctx.rng, ctx.room
    base = seat.position[:2] if anchor is None else anchor
    for _ in range(40):
        if anchor is None:
            ang, dist = seat.yaw + rng.uniform(-0.9, 0.9), rng.uniform(1.0, 1.6)
        else:
            ang, dist = seat.yaw + rng.uniform(-0.5, 0.5), rng.uniform(*ctx.cfg.conversation_distance)
        xy = base + dist * np.array([np.cos(ang), np.sin(ang)])
        between = base + np.linspace(0.3, 1.0, 5)[:, None] * (xy - base)
        if room.is_free(xy, 0.4) and np.all(room.is_free(between[1:], 0.2, exclude_items=(seat.item,))):
            return xy
    raise _Retry("no standing spot near the seat")


def _sc_sitting(ctx: _Ctx) -> tuple[Track, Track]:
    rng, room = ctx.rng, ctx.room
    pairs = _seat_pairs(room)
    free = [s for s in room.seats if s.free_front]
    variant = rng.choice(["both", "one", "sit_down", "stand_up"], p=[0.3, 0.2, 0.25, 0.25])
    if variant == "both" and not pairs:
        variant = "one"
    if variant in ("sit_down", "stand_up") and not free:
        variant = "one"
    if not room.seats:
        raise _Retry("no seats")
    pa, pb = ctx.people
    if variant == "both":
        s1, s2 = pairs[int(rng.integers(len(pairs)))]
        ta, tb = _track_on_seat(ctx, pa, s1), _track_on_seat(ctx, pb, s2)
        ctx.phases.append("sitting")
        _converse(ctx, ta, tb, 0, ctx.n, "sitting")
        return ta, tb
    seat = free[int(rng.integers(len(free)))] if variant in ("sit_down", "stand_up") else \
        room.seats[int(rng.integers(len(room.seats)))]
    # the other person: seated on a paired seat or standing in front
    other_seat = None
    if variant != "one" and rng.random() < 0.4:
        partners = [t if s is seat else s for s, t in pairs if seat in (s, t)]
        other_seat = partners[int(rng.integers(len(partners)))] if partners else None
    solver = _solver(ctx, pa)
    stand_xy = _standing_spot_for_seat(pa, seat, solver)[0] if variant != "one" else None
    if other_seat is not None:
        tb = _track_on_seat(ctx, pb, other_seat)
    else:
        xy = _stand_near_seat(ctx, seat, stand_xy)
        look = seat.position[:2] if stand_xy is None else stand_xy
        tb = Track(pb, ctx.n, ctx.fps, xy, _face(xy, look) + rng.normal(0, 0.1))
    if variant == "one":
        ta = _track_on_seat(ctx, pa, seat)
        ctx.phases.append("sitting")
        _converse(ctx, ta, tb, 0, ctx.n, "sitting")
        return ta, tb
    if variant == "sit_down":
        xy, yaw = _standing_spot_for_seat(pa, seat, solver)
        ta = Track(pa, ctx.n, ctx.fps, xy, yaw)
        ta.seat_angles = solver.solve(seat.height)
        t_s = ctx.frames(rng.uniform(1.0, 5.0))
        _converse(ctx, ta, tb, 0, t_s, "conversation")
        ta.seat = None
        ta.seat_angles = solver.solve(seat.height)
        t_e = ta.sit_transition(rng.uniform(1.2, 1.8), down=True)
        ta.seat = ta.used_seat = seat
        tb.stand(t_e) if tb.seat is None else tb.seated(t_e, tb.seat, _solver(ctx, pb))
        ctx.phases.extend(["conversation", "sit_down"])
        ctx.seg("sit_down", t_s, t_e, "a")
        _converse(ctx, ta, tb, t_e, ctx.n, "sitting")
        return ta, tb
    # stand up, then keep talking or walk up to the other person
    ta = _track_on_seat(ctx, pa, seat)
    t_s = ctx.frames(rng.uniform(1.0, 4.0))
    _converse(ctx, ta, tb, 0, t_s, "sitting")
    ta.seat = None
    t_e = ta.sit_transition(rng.uniform(1.2, 1.8), down=False)
    ctx.seg("stand_up", t_s, t_e, "a")
    ctx.phases.append("stand_up")
    walk_to = None
    if tb.seat is None and rng.random() < 0.6:
        goal = tb.xy0 + np.array([np.cos(tb.psi[0]), np.sin(tb.psi[0])]) * rng.uniform(*ctx.cfg.conversation_distance)
        if room.is_free(goal, 0.4) and np.linalg.norm(goal - ta.pos) > 0.8:
            walk_to = room.plan_path(ta.pos, goal, 0.35)
    tb.stand(t_e) if tb.seat is None else tb.seated(t_e, tb.seat, _solver(ctx, pb))
    if walk_to is not None:
        e = ta.walk(walk_to, face=tb.xy0)
        ctx.look_ahead[t_e:e, 0] = ta.walking[t_e:e]
        ctx.seg("walk", t_e, e, "a")
        ctx.phases.append("approach")
        if e < ctx.n:
            ta.stand(e)
            ta.turn(_face(ta.pos, tb.pos))
            tb.stand(ta.t)
        t_e = max(ta.t, e)
    elif tb.seat is None and t_e < ctx.n:  # stood up facing away from the seat: turn to the other person
        ta.turn(_face(ta.pos, tb.pos))
        tb.stand(ta.t)
        t_e = ta.t
    if t_e < ctx.n:
        ctx.phases.append("conversation")
        _converse(ctx, ta, tb, t_e, ctx.n)
    return ta, tb


def _plan_handover(ctx: _Ctx, ta: Track, tb: Track, t0: int) -> bool:
    """Schedule a hand-over starting at frame ``t0`` (both standing still, facing): the giver extends a hand, the
    receiver reaches so that its wrist meets the giver's hand, they hold, then both retract. False when it does not
    fit in the episode."""
    rng = ctx.rng
    giver, recv = (ta, tb) if rng.random() < 0.5 else (tb, ta)
    reach = ctx.frames(rng.uniform(0.7, 1.0))
    hold = ctx.frames(rng.uniform(0.5, 0.9))
    back = ctx.frames(rng.uniform(0.6, 0.9))
    lag = ctx.frames(rng.uniform(0.15, 0.35))
    if t0 < 0 or t0 + reach + lag + hold + back >= ctx.n:
        return False
    n = ctx.n
    t = np.arange(n)
    m_g = np.clip((t - t0) / reach, 0, 1) - np.clip((t - (t0 + reach + lag + hold)) / back, 0, 1)
    m_r = np.clip((t - t0 - lag) / reach, 0, 1) - np.clip((t - (t0 + reach + lag + hold)) / back, 0, 1)
    m_g, m_r = _smoothstep(m_g), _smoothstep(m_r)
    hold_sl = slice(t0 + reach + lag, t0 + reach + lag + hold)
    # lean towards the other person while reaching
    for tr, m in ((giver, m_g), (recv, m_r)):
        tr.upper[:, mo.J["spine1"], 0] += 0.12 * m
        tr.upper[:, mo.J["spine2"], 0] += 0.08 * m
    g_side = "right" if giver.p.right_handed else "left"
    r_side = "right" if recv.p.right_handed else "left"
    jg, rg = giver.room_fk()
    jr, rr = recv.room_fk()
    sg = jg[hold_sl, mo.J[g_side + "_shoulder"]].mean(0)
    sr = jr[hold_sl, mo.J[r_side + "_shoulder"]].mean(0)
    lg, lr = giver.p.arm_length, recv.p.arm_length
    span = float(np.linalg.norm((sr - sg)[:2]))
    if span > 0.86 * (lg + lr):
        raise _Retry("hand-over out of reach")
    alpha = lg / (lg + lr)
    meet = sg + alpha * (sr - sg)
    drop = min(np.sqrt(max((0.86 * lg) ** 2 - (alpha * span) ** 2, 0.0)),
               np.sqrt(max((0.86 * lr) ** 2 - ((1 - alpha) * span) ** 2, 0.0)))
    meet[2] -= 0.8 * drop
    # giver's wrist: from its own path to the meeting point
    wg = jg[:, mo.J[g_side + "_wrist"]]
    target_g = wg + m_g[:, None] * (meet - wg)
    sh, el, _ = mo.arm_ik(jg, rg, target_g, g_side, giver.p.height, _pole(giver, g_side))
    giver.ik.append((g_side, sh, el, np.clip(m_g * 3, 0, 1)))
    hand = giver.room_fk()[0][:, mo.J[g_side + "_hand"]]
    wr = jr[:, mo.J[r_side + "_wrist"]]
    target_r = wr + m_r[:, None] * (hand - wr)
    sh, el, _ = mo.arm_ik(jr, rr, target_r, r_side, recv.p.height, _pole(recv, r_side))
    recv.ik.append((r_side, sh, el, np.clip(m_r * 3, 0, 1)))
    ctx.handover[hold_sl] = True
    ctx.arms_busy = np.maximum(ctx.arms_busy, ((m_g > 0) | (m_r > 0)).astype(float))
    ctx.handover_roles = (giver, recv, g_side, r_side)
    ctx.seg("handover", t0, t0 + reach + lag + hold + back, "a" if giver is ta else "b")
    return True


def _pole(tr: Track, side: str) -> np.ndarray:
    out = 1.0 if side == "left" else -1.0
    left = np.stack([-np.sin(tr.psi), np.cos(tr.psi), np.zeros(tr.n)], 1)
    fwd = np.stack([np.cos(tr.psi), np.sin(tr.psi), np.zeros(tr.n)], 1)
    return np.array([0.0, 0.0, -1.0]) + 0.6 * out * left - 0.3 * fwd


# ---- upper body: gaze, gestures, nods -----------------------------------------------------------------------------


def _upper_body(ctx: _Ctx, tracks: tuple[Track, Track]) -> None:
    rng, n, fps = ctx.rng, ctx.n, ctx.fps
    heads = [tr.head_room() for tr in tracks]
    for i, tr in enumerate(tracks):
        other = heads[1 - i]
        me = heads[i]
        fwd = np.stack([np.cos(tr.psi), np.sin(tr.psi), np.zeros(n)], 1)
        ahead = me + 2.0 * fwd - np.array([0.0, 0.0, 0.6])
        to_other = other - me
        ang = np.abs(_wrap(np.arctan2(to_other[:, 1], to_other[:, 0]) - tr.psi))
        dist = np.linalg.norm(to_other[:, :2], axis=1)
        talking = ctx.talk == (i + 1)
        listening = ctx.talk == (2 - i)
        look_other = ~ctx.look_ahead[:, i] | ((ang < 1.0) & (dist < 5.0))
        # walking side by side and talking: look at the partner now and then
        chat = ctx.look_ahead[:, i] & (ctx.talk > 0)
        glance_partner = np.zeros(n, bool)
        t = 0
        while t < n:
            t += int(rng.uniform(0.8, 2.5) * fps)
            glance_partner[t:t + int(rng.uniform(0.5, 1.2) * fps)] = True
        look_other = look_other | (chat & glance_partner & (ang < 1.6))
        target = np.where(look_other[:, None], other, ahead)
        # glances away during conversations
        t = int(rng.uniform(0.5, 3.0) * fps)
        while t < n:
            dur = int(rng.uniform(0.4, 1.2) * fps)
            away = np.array([rng.normal(0, 1.0), rng.normal(0, 1.0), rng.uniform(-0.8, 0.3)])
            if not ctx.look_ahead[t, i]:
                target[t:t + dur] = target[t:t + dur] + away
            t += dur + int(rng.uniform(1.5, 5.0) * fps)
        yaw, pitch = mo.gaze_angles(me, tr.psi, target)
        yaw, pitch = mo.smooth(yaw, 3.0), mo.smooth(pitch, 3.0)
        mo.apply_gaze(tr.upper, yaw, pitch)
        # gestures (talker) and still arms / nods (listener)
        moving = tr.walking.astype(float)
        sitting = tr.sit > 0.5
        busy = np.clip(mo.smooth(ctx.arms_busy, 6.0) * 2.0 + ctx.arms_busy, 0.0, 1.0)
        g = mo.smooth(talking.astype(float), 6.0) * (1.0 - 0.6 * moving) * (1.0 - 0.3 * sitting)
        g = g * (1.0 - busy)
        tr.upper += mo.gesture_pose(tr.p, rng, n, fps, g)
        lw = mo.smooth((listening & ~tr.walking & ~sitting).astype(float), 6.0)
        tr.upper += mo.listen_pose(tr.p, lw)
        tr.upper[:, mo.HEAD, 0] += mo.nod_signal(rng, listening & ctx.conversing, fps, tr.p.nod_amp)


# ---- episode assembly ---------------------------------------------------------------------------------------------


def _draw_scenario(rng: np.random.Generator, w: ScenarioWeights) -> str:
    p = np.array([getattr(w, s) for s in SCENARIOS], np.float64)
    if np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"scenario weights must be >= 0 with a positive sum, got {w}")
    return SCENARIOS[int(rng.choice(len(SCENARIOS), p=p / p.sum()))]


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
        scenario = _draw_scenario(rng, cfg.scenarios)
        people = [mo.Person.sample(rng, cfg.height_range, cfg.speed_range) for _ in range(2)]
        needs_seat = scenario == "sitting"
        room = generate_room(rng, cfg.room_size, cfg.wall_height, min_free_seats=1 if needs_seat else 0,
                             min_seats=2 if needs_seat else 0)
        ctx = _Ctx(rng, cfg, room, people)
        try:
            if scenario == "approach":
                tracks = _sc_approach(ctx)
            elif scenario == "conversation":
                tracks = _sc_conversation(ctx)
            elif scenario == "handover":
                tracks = _sc_conversation(ctx, handover=True)
            elif scenario == "side_by_side":
                tracks = _sc_side_by_side(ctx)
            else:
                tracks = _sc_sitting(ctx)
        except _Retry:
            continue
        for tr in tracks:
            if tr.t < n:
                tr.stand(n) if tr.sit[tr.t - 1] < 0.5 else tr.seated(n, tr.seat, _solver(ctx, tr.p))
        _upper_body(ctx, tracks)
        return _assemble(ctx, tracks, seed, rng)
    raise RuntimeError(f"generate_episode({seed}): no scenario fitted in 30 attempts")


def _assemble(ctx: _Ctx, tracks: tuple[Track, Track], seed: int, rng: np.random.Generator) -> Episode:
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


# ---- splits -------------------------------------------------------------------------------------------------------


def split_seeds(split: str, n: int, cfg: SyntheticConfig | None = None) -> list[int]:
    """The first ``n`` seeds of ``split`` ("train", "val", "test"); the splits' seed ranges are disjoint."""
    cfg = default_config() if cfg is None else cfg
    r = cfg.splits
    starts = {"train": r.train_start, "val": r.val_start, "test": r.test_start}
    if split not in starts:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    bounds = sorted((v, k) for k, v in starts.items())
    for (a, ka), (b, kb) in zip(bounds, bounds[1:], strict=False):
        if a + r.size > b:
            raise ValueError(f"seed ranges of {ka!r} and {kb!r} overlap (size {r.size})")
    if not 0 <= n <= r.size:
        raise ValueError(f"split {split!r} has {r.size} seeds; asked for {n}")
    return list(range(starts[split], starts[split] + n))


# ---- interactee estimation noise ----------------------------------------------------------------------------------


def noisy_interactee(seq: SmplSequence, rng: np.random.Generator, cfg: InteracteeNoise | SyntheticConfig | None = None,
                     camera_pos: np.ndarray | None = None, camera_quat: np.ndarray | None = None,
                     fps: float = 30.0) -> tuple[SmplSequence, np.ndarray]:
    """An EgoHMR-style estimate of ``seq``: (noisy sequence, valid (T,) bool).

    Rotation noise on SO(3) (``exp(w) @ R`` per joint and frame, temporally correlated), translation noise whose
    standard deviation grows with the distance to the camera and is larger along the viewing ray, a noisy body shape,
    and dropouts: random gaps, plus frames where the interactee's pelvis is outside the camera's horizontal field of
    view (when ``camera_quat`` is given). Invalid frames hold the last valid estimate (the first valid one before it).
    Without ``camera_pos`` distances are measured from the origin of ``seq``'s frame (the canonical window frame puts
    the camera there).
    """
    if cfg is None:
        cfg = default_config().noise
    elif isinstance(cfg, SyntheticConfig):
        fps = cfg.fps
        cfg = cfg.noise
    t = len(seq)
    corr = cfg.correlation_frames

    def noise(shape, sigma):
        x = rng.normal(0.0, 1.0, size=shape)
        if corr > 0:
            x = mo.smooth(x, corr)
            x /= max(float(np.std(x)), 1e-9)
        return x * sigma

    go = rot.np_aa_to_mat(noise((t, 3), math.radians(cfg.orient_sigma_deg))) @ rot.np_aa_to_mat(
        seq.global_orient.astype(np.float64))
    bp = rot.np_aa_to_mat(noise((t, 23, 3), math.radians(cfg.pose_sigma_deg))) @ rot.np_aa_to_mat(
        seq.body_pose.astype(np.float64))
    pelvis = seq.transl.astype(np.float64)
    cam = np.zeros((t, 3)) if camera_pos is None else np.asarray(camera_pos, np.float64).reshape(-1, 3)
    ray = pelvis - cam
    dist = np.linalg.norm(ray, axis=1, keepdims=True)
    ray_u = ray / np.maximum(dist, 1e-9)
    sigma = cfg.transl_sigma_m + cfg.transl_sigma_per_m * dist
    dt = noise((t, 3), 1.0) * sigma
    dt = dt + (cfg.depth_factor - 1.0) * (dt * ray_u).sum(1, keepdims=True) * ray_u
    transl = pelvis + dt
    betas = seq.betas.astype(np.float64) + rng.normal(0.0, cfg.betas_sigma, size=seq.betas.shape)
    valid = np.ones(t, bool)
    if cfg.dropout_rate_hz > 0:
        k = rng.poisson(cfg.dropout_rate_hz * t / fps)
        for s in rng.integers(0, t, size=k):
            valid[s:s + int(rng.integers(cfg.dropout_frames[0], cfg.dropout_frames[1] + 1))] = False
    if camera_quat is not None and cfg.fov_deg > 0:
        rc = rot.np_quat_xyzw_to_mat(np.asarray(camera_quat, np.float64).reshape(-1, 4))
        local = np.einsum("tji,tj->ti", rc, ray)  # headset frame: x forward, y left
        valid &= (local[:, 0] > 0) & (np.abs(np.arctan2(local[:, 1], local[:, 0])) < math.radians(cfg.fov_deg) / 2)
    out = SmplSequence(rot.np_mat_to_aa(go), rot.np_mat_to_aa(bp), transl, betas, seq.gender, seq.model)
    if valid.any() and not valid.all():
        idx = np.where(valid, np.arange(t), -1)
        idx = np.maximum.accumulate(idx)
        idx[idx < 0] = int(np.flatnonzero(valid)[0])
        out = SmplSequence(out.global_orient[idx], out.body_pose[idx], out.transl[idx], out.betas, out.gender,
                           out.model)
    return out, valid
